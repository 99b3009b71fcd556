"""kinetext's body terms (loss.lambda_bone, lambda_contact, lambda_accel): zero on the ground truth, positive on a
perturbed motion and decreasing along their own gradient, padding never counts, and off (0) in every preset, so the
paper's objective and the existing checkpoints are unchanged."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch
from model_fixtures import ENCODER_INFO, synthetic_store, tiny_config, word_features
from synthetic_motion import t_pose, walking_turning

from kinetext.config import PRESETS, LossConfig, TrainConfig, preset, set_option
from kinetext.generation.generate import BUNDLED_CHECKPOINT
from kinetext.models.bundle import load_bundle, read_header
from kinetext.models.losses import (
    bone_loss,
    contact_loss,
    dynamics_loss,
    gt_contacts,
    local_joints,
    world_steps,
)
from kinetext.motion.contacts import foot_contacts
from kinetext.motion.representation import from_features, to_features
from kinetext.skeleton import JOINT_INDEX, KIT
from kinetext.training.trainer import Trainer

NEW = ("lambda_bone", "lambda_contact", "lambda_accel", "body_scale_mm")
LAMBDAS = NEW[:3]
FPS = 12.5
SCALE = 10.0


def _raw(positions: np.ndarray) -> torch.Tensor:
    return torch.tensor(to_features(positions), dtype=torch.float64)[None]


def _mask(t: int, valid: int | None = None) -> torch.Tensor:
    m = torch.zeros(1, t, dtype=torch.bool)
    m[:, : t if valid is None else valid] = True
    return m


def _descends(fn, x: torch.Tensor, steps: int = 5, lr: float = 0.02) -> list[float]:
    """fn(x) along a few gradient steps of fixed length (small: the turn-rate channel is in rad per frame)."""
    x = x.clone().requires_grad_(True)
    values = []
    for _ in range(steps):
        v = fn(x)
        values.append(float(v.detach()))
        (g,) = torch.autograd.grad(v, x)
        with torch.no_grad():
            x -= lr * g / g.norm().clamp(min=1e-12)
    return values


def _standing(frames: int = 30) -> np.ndarray:
    return np.repeat(t_pose()[None], frames, axis=0)


# ---- the geometry the terms read --------------------------------------------------------------------------------
def test_world_steps_and_bones_match_the_reconstructed_positions():
    p = walking_turning(50)
    raw = _raw(p)
    q = from_features(raw[0].numpy()).astype(np.float64)  # the world motion the features encode
    steps = world_steps(raw)[0].numpy()
    np.testing.assert_allclose(np.linalg.norm(steps, axis=-1), np.linalg.norm(np.diff(q, axis=0), axis=-1), atol=1e-3)
    bones = torch.linalg.norm(local_joints(raw)[0, :, 1:] - local_joints(raw)[0, :, list(KIT.parents[1:])], dim=-1)
    np.testing.assert_allclose(bones.numpy(), KIT.bone_lengths(q), atol=1e-3)
    # the contact flags are the store's (foot_contacts) on every step
    gc = gt_contacts(_raw(_standing()), FPS)[0].numpy()
    np.testing.assert_array_equal(gc, foot_contacts(_standing(), FPS)[:-1].astype(bool))
    assert gc.all()


# ---- each term: 0 on the truth, > 0 on a perturbation, decreasing along its gradient, masked ---------------------
def test_bone_term():
    p = walking_turning(40)
    gt = _raw(p)
    mask = _mask(40)
    assert float(bone_loss(gt, gt, mask, SCALE)) == 0.0
    stretched = p.copy()
    wrist = JOINT_INDEX["LW"]
    stretched[10:20, wrist] += np.array([40.0, 0.0, 0.0])  # the forearm 4 cm longer for 10 frames
    pred = _raw(stretched)
    v = _descends(lambda x: bone_loss(x, gt, mask, SCALE), pred)
    assert v[0] > 0.01 and all(b < a for a, b in zip(v, v[1:], strict=False))
    # frames beyond the mask never count
    assert float(bone_loss(pred, gt, _mask(40, 10), SCALE)) == pytest.approx(0.0, abs=1e-9)
    assert float(bone_loss(pred, gt, _mask(40, 15), SCALE)) > 0
    # a moved (not stretched) body costs nothing: the term sees lengths only
    moved = p + np.array([300.0, 0.0, -200.0])
    assert float(bone_loss(_raw(moved), gt, mask, SCALE)) == pytest.approx(0.0, abs=1e-6)


def test_contact_term_sees_the_world_slide_of_a_planted_foot():
    p = _standing(30)
    gt = _raw(p)
    mask = _mask(30)
    assert float(contact_loss(gt, gt, mask, FPS, SCALE)) == 0.0
    # the same local pose, gliding forward 30 mm per frame through the root trajectory only: the local joints are
    # exactly the ground truth's (L_R's joint channels see nothing), the feet slide in the world
    glide = gt.clone()
    glide[..., 62] = 30.0
    v = _descends(lambda x: contact_loss(x, gt, mask, FPS, SCALE), glide)
    assert v[0] > 0.5 and all(b < a for a, b in zip(v, v[1:], strict=False))
    spin = gt.clone()
    spin[..., 63] = 0.05  # turning in place on planted feet: the feet swing about the root
    assert float(contact_loss(spin, gt, mask, FPS, SCALE)) > 0.1
    # a foot slower than the truth is not penalised (the term is one-sided: excess slide only)
    walk = _raw(walking_turning(30))
    assert float(contact_loss(walk, walk, mask, FPS, SCALE)) == 0.0
    # no contact in the truth (a foot in the air) -> nothing to penalise
    lifted = p.copy()
    lifted[..., 1] += 500.0
    air = _raw(lifted)
    assert not gt_contacts(air, FPS).any()
    glide_air = air.clone()
    glide_air[..., 62] = 30.0
    assert float(contact_loss(glide_air, air, mask, FPS, SCALE)) == 0.0
    # steps reaching into padding never count
    late = gt.clone()
    late[:, 20:, 62] = 30.0
    assert float(contact_loss(late, gt, _mask(30, 20), FPS, SCALE)) == 0.0
    assert float(contact_loss(late, gt, _mask(30, 22), FPS, SCALE)) > 0


def test_dynamics_term():
    p = walking_turning(40)
    gt = _raw(p)
    mask = _mask(40)
    assert float(dynamics_loss(gt, gt, mask, SCALE)) == 0.0
    rng = np.random.default_rng(0)
    jitter = p + rng.normal(0, 15.0, p.shape)  # 15 mm of per-frame noise on every joint
    pred = _raw(jitter)
    v = _descends(lambda x: dynamics_loss(x, gt, mask, SCALE), pred)
    assert v[0] > 0.5 and all(b < a for a, b in zip(v, v[1:], strict=False))
    # a constant offset of the whole motion has the truth's velocities and accelerations
    assert float(dynamics_loss(_raw(p + np.array([100.0, 0.0, 50.0])), gt, mask, SCALE)) == pytest.approx(0, abs=1e-6)
    # a frozen motion (the mean-regression failure) costs; the truth's speed is what it matches
    frozen = _raw(np.repeat(p[:1], 40, axis=0))
    assert float(dynamics_loss(frozen, gt, mask, SCALE)) > 0.5
    late = pred.clone()
    late[:, :20] = gt[:, :20]
    assert float(dynamics_loss(late, gt, _mask(40, 20), SCALE)) == pytest.approx(0.0, abs=1e-9)
    assert float(dynamics_loss(late, gt, _mask(40, 25), SCALE)) > 0


def test_terms_are_batched_per_item():
    """One item's error does not leak into another's share beyond the pooled mean; a batch of two equals the
    pooled mean of its items weighted by their valid elements."""
    a, b = _raw(walking_turning(30)), _raw(walking_turning(30))
    pa = _raw(walking_turning(30) + np.random.default_rng(1).normal(0, 10, (30, 21, 3)))
    x = torch.cat([pa, b])
    t = torch.cat([a, b])
    m = torch.ones(2, 30, dtype=torch.bool)
    for fn in (lambda x, t, m: bone_loss(x, t, m, SCALE), lambda x, t, m: dynamics_loss(x, t, m, SCALE)):
        both = float(fn(x, t, m))
        assert both == pytest.approx(0.5 * float(fn(pa, a, m[:1])), rel=1e-6)


# ---- the model and the trainer --------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def body_run(tmp_path_factory):
    store = synthetic_store(tmp_path_factory.mktemp("store") / "s", n_train=8, n_val=4)
    cfg = tiny_config(epochs=1)
    for a in ("loss.lambda_bone=0.004", "loss.lambda_contact=0.006", "loss.lambda_accel=0.02"):
        cfg = set_option(cfg, a)
    out = tmp_path_factory.mktemp("run")
    t = Trainer(cfg, store, out, word_features(), ENCODER_INFO, progress=False)
    t.fit()
    return t, out, store


def test_the_terms_enter_the_total_and_the_checkpoint_header(body_run):
    t, out, store = body_run
    batch = t.train_ds.batch(list(range(4)), 0)
    losses = t.model.training_losses(batch)
    lc = t.config.loss
    assert {"bone", "contact", "accel"} <= set(losses)
    assert all(torch.isfinite(losses[k]) for k in ("bone", "contact", "accel", "total"))
    off = dataclasses.replace(lc, lambda_bone=0.0, lambda_contact=0.0, lambda_accel=0.0)
    t.model.loss_cfg = off
    try:
        torch.manual_seed(0)
        base = t.model.training_losses(batch)
    finally:
        t.model.loss_cfg = lc
    assert not {"bone", "contact", "accel"} & set(base)
    extra = lc.lambda_bone * losses["bone"] + lc.lambda_contact * losses["contact"] + lc.lambda_accel * losses["accel"]
    assert float(losses["total"].detach()) == pytest.approx(float((base["total"] + extra).detach()), rel=1e-5)
    t.model.zero_grad()
    (losses["bone"] + losses["accel"]).backward()
    assert any(p.grad is not None and float(p.grad.abs().sum()) > 0 for p in t.model.decoder.parameters())
    # header round trip
    ck = load_bundle(out / "best.safetensors")
    assert (ck.config.loss.lambda_bone, ck.config.loss.lambda_contact, ck.config.loss.lambda_accel) == (
        0.004,
        0.006,
        0.02,
    )
    assert TrainConfig.from_dict(read_header(out / "best.safetensors")["config"]).loss == lc
    # the stats are not saved in the state dict (the header holds them): a loaded model needs them set again
    assert "feature_mean" not in ck.model.state_dict()
    with pytest.raises(ValueError, match="set_feature_stats"):
        ck.model.training_losses(batch)
    ck.model.set_feature_stats(store.stats.mean, store.stats.std, store.fps)
    assert torch.isfinite(ck.model.training_losses(batch)["total"])


def test_off_total_is_the_existing_objective(body_run):
    """With the three weights at 0 the total is exactly the sum of the existing terms (nothing else enters)."""
    t, _, _ = body_run
    lc = dataclasses.replace(t.config.loss, lambda_bone=0.0, lambda_contact=0.0, lambda_accel=0.0)
    model = t.model
    model.loss_cfg = lc
    try:
        torch.manual_seed(0)
        out = model.training_losses(t.train_ds.batch(list(range(4)), 0))
    finally:
        model.loss_cfg = t.config.loss
    expected = out["rec_pose"] + out["rec_text"] + lc.lambda_e * out["embed"] + lc.lambda_m * out["manifold"]
    expected = expected + lc.lambda_v * out["velocity"] + lc.lambda_g * out["g_loss"]
    assert float(out["total"].detach()) == pytest.approx(float(expected.detach()), rel=1e-6)


# ---- presets and existing checkpoints unchanged ----------------------------------------------------------------
def test_presets_are_unchanged_and_keep_the_terms_off():
    for name in PRESETS:
        c = preset(name)
        assert all(getattr(c.loss, k) == 0.0 for k in LAMBDAS)
        d = c.to_dict()
        old = {**d, "loss": {k: v for k, v in d["loss"].items() if k not in NEW}}  # a config from before the terms
        assert TrainConfig.from_dict(old).to_dict() == d
    assert set(dataclasses.asdict(LossConfig())) - set(NEW) == {
        "lambda_m", "lambda_v", "lambda_e", "lambda_g", "smooth_l1_beta", "lambda_start", "lambda_traj",
        "traj_scale_frames", "lambda_extremes", "lambda_window_extremes", "window_frames",
    }  # fmt: skip
    assert dataclasses.asdict(preset("paper").loss) == {
        **dict.fromkeys(LAMBDAS, 0.0), "body_scale_mm": 10.0, "lambda_m": 0.001, "lambda_v": 0.1, "lambda_e": 0.1,
        "lambda_g": 0.001, "smooth_l1_beta": 1.0, "lambda_start": 0.0, "lambda_traj": 0.0, "traj_scale_frames": 12.5,
        "lambda_extremes": 0.0, "lambda_window_extremes": 0.0, "window_frames": 5,
    }  # fmt: skip


def test_the_bundled_checkpoint_loads_with_its_recipe():
    header = read_header(BUNDLED_CHECKPOINT)["config"]
    ck = load_bundle(BUNDLED_CHECKPOINT)
    assert all(getattr(ck.config.loss, k) == 0.0 for k in LAMBDAS)  # trained without the body terms
    assert ck.config.loss.lambda_extremes == 0.1  # kinetext's extremes term (docs/model.md "Brief events")
    assert ck.config.to_dict() == TrainConfig.from_dict(header).to_dict()
    assert not any(k.startswith("feature_") for k in ck.model.state_dict())


def test_validation_names_bad_weights():
    for bad, words in (("loss.lambda_bone=-1", "lambda_bone"), ("loss.lambda_accel=nan", "lambda_accel"),
                       ("loss.body_scale_mm=0", "body_scale_mm")):  # fmt: skip
        with pytest.raises(ValueError, match=words):
            set_option(preset("cpu"), bad)
    c = set_option(preset("cpu-follow"), "loss.lambda_contact=0.01")
    assert c.loss.lambda_contact == 0.01 and preset("cpu-follow").loss.lambda_contact == 0


def test_baselines_refuse_the_terms_they_would_ignore():
    from kinetext.config import preset

    cfg = preset("cpu")
    cfg.model.kind = "jl2p"
    cfg.validate()  # the paper's objective: nothing to ignore
    for name in ("lambda_traj", "lambda_extremes", "lambda_bone", "lambda_contact", "lambda_accel"):
        bad = preset("cpu")
        bad.model.kind = "lin"
        setattr(bad.loss, name, 0.1)
        with pytest.raises(ValueError, match=f"loss.{name} is a term of the 'ours' model only"):
            bad.validate()
