"""kinetext's extremes term (loss.lambda_extremes) and the length model's cap at the training crop length."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from model_fixtures import ENCODER_INFO, synthetic_store, tiny_config, word_features

from kinetext.config import preset, set_option
from kinetext.models.bundle import read_header, update_header
from kinetext.models.length import LengthModel
from kinetext.models.losses import extremes_loss, masked_smooth_l1, windowed_extremes_loss
from kinetext.training.trainer import Trainer, fit_length, length_cap


def _jump(t: int, at: int, height: float = 3.0) -> torch.Tensor:
    """(1, t, 64) standing still, with channel 0 (root height) raised by `height` std for 3 frames from `at`."""
    x = torch.zeros(1, t, 64)
    x[0, at : at + 3, 0] = height
    return x


def test_extremes_ignore_timing_and_see_a_missing_peak():
    mask = torch.ones(1, 40, dtype=torch.bool)
    target = _jump(40, 10)
    assert float(extremes_loss(target, target, mask)) == 0.0
    late = _jump(40, 30)  # the same jump 20 frames later: the per-frame loss pays, the extremes term does not
    assert float(extremes_loss(late, target, mask)) == 0.0
    assert float(masked_smooth_l1(late, target, mask)) > 0.0
    flat = torch.zeros(1, 40, 64)  # no jump: what the per-frame average of many timings gives
    missing = float(extremes_loss(flat, target, mask))
    assert missing == pytest.approx((3.0 - 0.5) / 128)  # one of 128 extremes off by 3 (smooth-l1, beta 1)
    half = float(extremes_loss(_jump(40, 20, 1.5), target, mask))
    assert 0.0 < half < missing


def test_windowed_extremes_prefer_a_peak_a_frame_or_two_off_to_no_peak():
    mask = torch.ones(1, 40, dtype=torch.bool)
    target = _jump(40, 10)
    unit = 2.5 / (40 * 128)  # one running extreme off by 3 std (smooth-l1, beta 1), of 40 frames x 128
    assert float(windowed_extremes_loss(target, target, mask, 5)) == 0.0
    flat = torch.zeros(1, 40, 64)  # no jump
    late = _jump(40, 12)  # the jump two frames late
    assert float(windowed_extremes_loss(flat, target, mask, 5)) == pytest.approx(7 * unit)
    assert float(windowed_extremes_loss(late, target, mask, 5)) == pytest.approx(4 * unit)  # better than none
    assert float(masked_smooth_l1(late, target, mask)) > float(masked_smooth_l1(flat, target, mask))  # L_R: worse
    assert float(windowed_extremes_loss(_jump(40, 30), target, mask, 5)) == pytest.approx(14 * unit)  # far off
    padded = torch.cat([target, torch.full((1, 5, 64), 9.0)], 1)  # padding never enters a window
    pad_mask = torch.cat([mask, torch.zeros(1, 5, dtype=torch.bool)], 1)
    assert float(windowed_extremes_loss(padded, torch.cat([target, flat[:, :5]], 1), pad_mask, 5)) == 0.0
    pred = flat.clone().requires_grad_()
    windowed_extremes_loss(pred, target, mask, 5).backward()
    assert pred.grad[0, 8:15, 0].abs().sum() > 0 and pred.grad[0, 20:, 0].abs().sum() == 0  # pushed up near the peak


def test_extremes_mask_padding_and_pass_gradients():
    target = _jump(40, 10)
    mask = torch.ones(1, 40, dtype=torch.bool)
    mask[0, 20:] = False
    pred = torch.zeros(1, 40, 64)
    pred[0, 25:, 0] = 3.0  # a "jump" in the padding does not count
    assert float(extremes_loss(pred, target, mask)) == float(extremes_loss(torch.zeros(1, 40, 64), target, mask))
    empty = torch.zeros(2, 40, dtype=torch.bool)
    empty[0] = True  # a sequence without valid frames contributes nothing, and nothing is NaN
    both = extremes_loss(torch.zeros(2, 40, 64), torch.cat([target, target]), empty)
    assert float(both) == pytest.approx(float(extremes_loss(torch.zeros(1, 40, 64), target, empty[:1])))
    p = torch.zeros(1, 40, 64, requires_grad=True)
    extremes_loss(p, target, torch.ones(1, 40, dtype=torch.bool)).backward()
    assert float(p.grad[0, :, 0].abs().sum()) > 0 and p.grad[0, :, 0].nonzero().numel() >= 1


def test_the_term_trains_is_logged_and_stays_off_in_presets(tmp_path):
    for name in ("paper", "cpu", "cpu-follow"):
        assert preset(name).loss.lambda_extremes == preset(name).loss.lambda_window_extremes == 0.0
    for bad, field in (("lambda_extremes=-1", "lambda_extremes"), ("lambda_window_extremes=-1", "window_extremes"),
                       ("window_frames=4", "window_frames must be odd")):  # fmt: skip
        with pytest.raises(ValueError, match=field):
            set_option(preset("cpu"), f"loss.{bad}")
    store = synthetic_store(tmp_path / "s", n_train=8, n_val=4)
    cfg = set_option(set_option(tiny_config(epochs=1), "loss.lambda_extremes=0.2"), "loss.lambda_window_extremes=0.5")
    t = Trainer(cfg, store, tmp_path / "run", word_features(), ENCODER_INFO, progress=False)
    losses = t.model.training_losses(t.train_ds.batch(list(range(4)), 0))
    assert float(losses["extremes"].detach()) > 0.0 and float(losses["window_extremes"].detach()) > 0.0
    t.fit()
    header = (tmp_path / "run" / "metrics.csv").read_text().splitlines()[0].split(",")
    assert "extremes" in header and "window_extremes" in header


def test_length_targets_are_capped_at_the_crop_length(tmp_path):
    store = synthetic_store(tmp_path / "s", n_train=12, n_val=4)
    cfg = tiny_config(epochs=1)
    t = Trainer(cfg, store, tmp_path / "run", word_features(), ENCODER_INFO, progress=False)
    frames = [store.clips[it.clip].frames for it in t.train_ds.items]
    cap = int(np.median(frames))
    assert max(frames) > cap
    capped = LengthModel.from_dict(fit_length(t.train_ds, None, 0, cap))
    free = LengthModel.from_dict(fit_length(t.train_ds, None, 0))
    assert capped.max_frames == cap and free.max_frames == max(frames)
    assert LengthModel.from_dict(t.length_model).max_frames <= cfg.data.max_frames  # the trainer caps in whole mode
    assert length_cap(cfg) == cfg.data.max_frames and length_cap(set_option(cfg, "data.mode=window")) is None
    t.fit()  # a checkpoint's length model can be replaced afterwards (experiments/refit_length.py), weights kept
    path = tmp_path / "run" / "best.safetensors"
    before = read_header(path)
    update_header(path, {"length_model": fit_length(t.train_ds, None, 0, cap)})
    after = read_header(path)
    assert after["length_model"]["max_frames"] == cap and after["weights_sha256"] == before["weights_sha256"]
    with pytest.raises(ValueError, match="may be set"):
        update_header(path, {"config": {}})


def test_a_resumed_metrics_file_keeps_its_columns(tmp_path):
    from kinetext.training.trainer import _CsvLog

    path = tmp_path / "metrics.csv"
    path.write_text("epoch,step,phase,total\n0,1,train,1.5\n")  # written before a loss key was added
    log = _CsvLog(path, True)
    log.write({"epoch": 1, "step": 2, "phase": "train", "total": 1.0, "extremes": 0.3})
    rows = path.read_text().splitlines()
    assert rows == ["epoch,step,phase,total", "0,1,train,1.5", "1,2,train,1.0"]
    log.drop_after(1)
    assert path.read_text().splitlines() == ["epoch,step,phase,total", "0,1,train,1.5"]
