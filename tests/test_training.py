"""The trainer: ablations train, early stopping stops, resume reproduces, L_R falls on real clips, the CLI runs."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from model_fixtures import ENCODER_INFO, bundle_of, real_store, synthetic_store, tiny_config, word_features

from kinetext.config import ABLATIONS, ModelConfig
from kinetext.models.bundle import load_bundle, read_header
from kinetext.training.trainer import Trainer


@pytest.fixture(scope="module")
def store(tmp_path_factory):
    return synthetic_store(tmp_path_factory.mktemp("store") / "s", n_train=12, n_val=4)


def _trainer(store, out, cfg):
    return Trainer(cfg, store, out, word_features(), ENCODER_INFO, progress=False)


@pytest.mark.parametrize("ablation", [None, *ABLATIONS])
def test_each_configuration_trains_one_step(store, tmp_path, ablation):
    t = _trainer(store, tmp_path / "run", tiny_config(ablation))
    before = {k: v.detach().clone() for k, v in t.model.named_parameters()}
    lr = t.config.optim.lr
    result = t.fit(max_steps=1)
    assert result.steps == 1
    delta = {k: (v.detach() - before[k]).abs() for k, v in t.model.named_parameters()}
    changed = {k for k, d in delta.items() if d.max() > 0}
    # Adam's first step moves a weight by lr * g / (|g| + eps): never more than lr, and lr wherever |g| >> eps
    assert max(float(d.max()) for d in delta.values()) <= lr * (1 + 1e-4)
    moved = torch.cat([delta[k].flatten() for k in changed])
    assert (moved > 0.9 * lr).float().mean() > 0.5
    trained = {k.split(".")[0] for k in changed}
    if ablation == "wo-jt":  # first stage: the pose autoencoder only; the sentence encoder is not trained yet
        assert "sentence_encoder" not in trained and {"pose_encoder", "decoder"} <= trained
    else:
        assert {"pose_encoder", "sentence_encoder", "decoder"} <= trained
    assert ("discriminator" in trained) == (ablation != "wo-lo")  # w/o Lo has no adversarial pair
    ck = load_bundle(tmp_path / "run" / "best.safetensors")
    assert ck.config.ablation == ablation
    assert (tmp_path / "run" / "config.json").exists() and (tmp_path / "run" / "metrics.csv").exists()


def test_two_stage_ablation_switches_stage(store, tmp_path):
    cfg = tiny_config("wo-jt", epochs=2)
    assert cfg.pose_stage_epochs == 1
    t = _trainer(store, tmp_path / "run", cfg)
    result = t.fit()
    assert result.epochs_run == 2 and t.model.stage == "text"
    rows = (tmp_path / "run" / "metrics.csv").read_text().splitlines()
    assert any(",train,pose," in r for r in rows) and any(",train,text," in r for r in rows)
    assert result.best_epoch == 1  # best checkpoints come from the final (text) stage only


def test_training_leaves_subnormal_floats_representable(store, tmp_path):
    # the trainer flushes denormals while it runs (speed); the process-wide flag must be restored afterwards
    _trainer(store, tmp_path / "run", tiny_config()).fit(max_steps=1)
    assert torch.tensor(1e-40, dtype=torch.float32).item() != 0.0


def test_early_stopping_really_stops(store, tmp_path):
    cfg = tiny_config(epochs=50, lr=0.0)  # nothing can improve after the first epoch
    cfg.patience = 2
    result = _trainer(store, tmp_path / "run", cfg).fit()
    assert result.stopped_early
    assert result.epochs_run == 3 and result.best_epoch == 0
    state = read_header(tmp_path / "run" / "latest.safetensors")["training_state"]
    assert state["stopped_early"] and state["epoch"] == 3
    again = _trainer(store, tmp_path / "run", cfg).fit(resume=True)  # a stopped run stays stopped
    assert again.epochs_run == 3 and again.steps == result.steps


def test_resume_reproduces_an_uninterrupted_run(store, tmp_path):
    cfg = tiny_config(epochs=3)  # 12 items / batch 4 = 3 steps per epoch
    full = _trainer(store, tmp_path / "full", cfg)
    full.fit()
    # a run "killed" mid-epoch 1 (after step 4, its latest checkpoint written), then resumed in a fresh trainer
    part = _trainer(store, tmp_path / "part", cfg)
    r = part.fit(max_steps=4)
    assert r.steps == 4
    state = read_header(tmp_path / "part" / "latest.safetensors")["training_state"]
    assert (state["epoch"], state["batch"], state["step"]) == (1, 1, 4)
    resumed = _trainer(store, tmp_path / "part", cfg)
    result = resumed.fit(resume=True)
    assert result.steps == 9 and result.epochs_run == 3
    for k, v in full.model.state_dict().items():
        assert torch.equal(v, resumed.model.state_dict()[k]), k
    for name in ("latest.safetensors", "best.safetensors"):
        a = load_bundle(tmp_path / "full" / name).model.state_dict()
        b = load_bundle(tmp_path / "part" / name).model.state_dict()
        assert all(torch.equal(a[k], b[k]) for k in a), name


def test_checkpoints_carry_the_runs_summary(store, tmp_path):
    import csv
    import hashlib

    cfg = tiny_config(epochs=3)
    result = _trainer(store, tmp_path / "run", cfg).fit()
    best = load_bundle(tmp_path / "run" / "best.safetensors").training.values
    with open(tmp_path / "run" / "metrics.csv") as fh:
        val = {int(r["epoch"]): r for r in csv.DictReader(fh) if r["phase"] == "val"}
    # the finished run, stamped on best.safetensors after the last epoch
    assert (best["epochs"], best["steps"], best["stopped_early"]) == (3, 9, False)
    assert best["best_epoch"] == result.best_epoch
    assert best["best_val"]["rec"] == pytest.approx(float(val[result.best_epoch]["rec"]), rel=1e-6)
    assert best["best_val"]["rec"] == pytest.approx(min(float(r["rec"]) for r in val.values()), rel=1e-6)
    assert set(best["best_val"]) >= {"rec", "total"}
    assert 0 < best["wall_seconds"] < 600
    index = (store.path / "index.json").read_bytes()
    assert best["store"]["index_sha256"] == hashlib.sha256(index).hexdigest()
    assert best["store"]["clips"] == len(store.clips)
    latest = load_bundle(tmp_path / "run" / "latest.safetensors").training.values
    assert latest["epochs"] == 3 and latest["best_epoch"] == best["best_epoch"]
    # the summary survives a resume: wall time adds up, epochs continue
    cfg5 = tiny_config(epochs=3)
    part = _trainer(store, tmp_path / "part", cfg5)
    part.fit(max_steps=4)
    first = read_header(tmp_path / "part" / "latest.safetensors")["training_state"]["wall_seconds"]
    _trainer(store, tmp_path / "part", cfg5).fit(resume=True)
    resumed = load_bundle(tmp_path / "part" / "best.safetensors").training.values
    assert resumed["epochs"] == 3 and resumed["steps"] == 9 and resumed["wall_seconds"] >= first


def test_checkpoints_without_a_summary_still_load(tmp_path):
    from model_fixtures import tiny_config as tc

    from kinetext.models.bundle import save_bundle, update_training_summary
    from kinetext.models.registry import build_model

    cfg = tc()
    cfg.model.text_dim = 8
    model = build_model(cfg)
    info = {"spec": "glove", "identity": "x", "dim": 8}
    path = save_bundle(tmp_path / "old.safetensors", bundle_of(model, cfg, np.zeros(64), np.ones(64), info, "zeros"))
    ck = load_bundle(path)
    assert ck.training is None and "training" not in ck.metadata
    update_training_summary(path, {"epochs": 82, "best_epoch": 78, "best_val": {"rec": 0.334}})
    again = load_bundle(path)
    assert again.training.best_val["rec"] == 0.334 and again.training.best_epoch == 78
    assert all(torch.equal(v, again.model.state_dict()[k]) for k, v in ck.model.state_dict().items())


def test_resume_refuses_a_different_config(store, tmp_path):
    cfg = tiny_config()
    _trainer(store, tmp_path / "run", cfg).fit(max_steps=1)
    other = tiny_config()
    other.loss.lambda_v = 0.5
    with pytest.raises(ValueError, match="different config"):
        _trainer(store, tmp_path / "run", other).fit(resume=True)


def test_default_initial_pose_is_a_training_first_frame(store, tmp_path):
    t = _trainer(store, tmp_path / "run", tiny_config())
    firsts = torch.from_numpy(t.train_ds.first_frames())
    assert any(torch.equal(t.model.default_initial_pose, f) for f in firsts)
    cfg = tiny_config()
    cfg.initial_pose = "mean_first_frame"
    t2 = _trainer(store, tmp_path / "run2", cfg)
    assert torch.allclose(t2.model.default_initial_pose, firsts.mean(0), atol=1e-5)


def test_length_model_is_stored(store, tmp_path):
    pytest.importorskip("kinetext.models.length")
    _trainer(store, tmp_path / "run", tiny_config()).fit(max_steps=1)
    ck = load_bundle(tmp_path / "run" / "best.safetensors")
    assert ck.length.model is not None and ck.length.stored["kind"] == "ridge-log-frames"
    assert ck.length.stored["fps"] == 12.5 == ck.length.model.fps


def test_short_run_on_real_clips_drives_reconstruction_down(bandai_dir, tmp_path):
    """8 real Bandai-Namco clips (2 s each): 80 steps cut the reconstruction loss L_R at least 3x (measured 3.9x)."""
    store = real_store(bandai_dir, tmp_path / "store", n=8, max_frames=24)
    cfg = tiny_config(epochs=80, lr=1e-2, lr_decay=1.0)
    cfg.model = ModelConfig(h1=8, h2=32, h=64, disc_hidden=16, disc_mlp=(16,))
    cfg.optim.batch_size = 8
    cfg.patience = 1000
    t = _trainer(store, tmp_path / "run", cfg)
    batch = t.train_ds.batch(list(range(8)), 0)
    with torch.no_grad():
        before = float(t.model.training_losses(batch)["rec"])
    t.fit()
    with torch.no_grad():
        after = float(t.model.training_losses(batch)["rec"])
    assert after < before / 3, (before, after)


def test_train_command(store, tmp_path, monkeypatch, capsys):
    from kinetext import cli
    from kinetext.training import trainer

    monkeypatch.setattr(trainer, "text_features", lambda spec, cache: (word_features(), ENCODER_INFO))
    out = tmp_path / "run"
    base = ["train", "--data", str(store.path), "--out", str(out), "--preset", "cpu", "--batch-size", "4",
            "--seed", "5", "--no-progress", "--threads", "1"]  # fmt: skip
    assert cli.main([*base, "--max-steps", "2"]) == 0
    assert "trained 2 steps" in capsys.readouterr().out
    saved = json.loads((out / "config.json").read_text())
    assert saved["seed"] == 5 and saved["optim"]["batch_size"] == 4 and saved["preset"] == "cpu"
    assert cli.main([*base, "--resume", "--max-steps", "3"]) == 0
    assert read_header(out / "latest.safetensors")["training_state"]["step"] == 3
