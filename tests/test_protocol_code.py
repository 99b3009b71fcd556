"""Protocol ghosh2021-code against small cases computed by hand from the official scripts' formulas.

The formulas (Complextext2animation, eval_APE.py / eval_AVE.py / eval_CEE_SEE.py), per whole window of `time`
frames of a (batch=1, frames, channels) array y (ground truth) and y_cap (generated):
- trajectory APE: sqrt(mse(y_cap[:, 0], y[:, 0])): frame 0, every channel;
- joint APE: sum over the joint's 3 channels c of sqrt(mse(y_cap[:, :, c], y[:, :, c]));
- trajectory AVE: |var(y[..., 0]) - var(y_cap[..., 0])| with 1/(frames - 1);
- CEE: sqrt(mse(z_pose(window), z_sentence)); SEE: sqrt(mse(z_p z_p^T, z_s z_s^T));
- each summed over windows, the sum divided by the number of sequences (also those with no whole window);
- decoding: a fresh `sample` per window from the previous window's last generated frame.
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
import torch

from kinetext.evaluation import pipeline, protocols
from kinetext.models.base import MotionTextModel
from kinetext.models.bundle import LengthPart, Normalisation

W = 4  # a small window, so that the cases fit on paper


def _case():
    gt_a = np.zeros((9, 64))  # 2 whole windows of 4; frame 8 is dropped, as the official loader drops it
    gen_a = np.zeros((9, 64))
    gen_a[:, 1] = 3.0  # Pelvis x: RMSE 3 in each window
    gen_a[:, 0] = np.arange(9.0)  # root height 0, 1, ..., 8
    gen_a[8, 1] = 100.0  # in the dropped frame: must not count
    gt_b = np.zeros((3, 64))  # no whole window: contributes nothing, counts in the divisor
    gen_b = np.full((3, 64), 50.0)
    return [gt_a, gt_b], [gen_a, gen_b]


def test_ape_and_ave_by_hand():
    gt, gen = _case()
    ape, ave, ape_j, _ = protocols.code_ape_ave(gt, gen, window=W)
    # Pelvis: 3 + 3 over the two windows of A, 0 for B, / 2 sequences
    assert ape["Pelvis"] == pytest.approx(3.0)
    # Trajectory: frame 0 of each window over 64 channels. Window 1: (height 0, pelvis x 3) -> sqrt(9/64) = 3/8;
    # window 2 (frame 4): (4, 3) -> sqrt(25/64) = 5/8. (3/8 + 5/8) / 2 = 0.5
    assert ape["Trajectory"] == pytest.approx(0.5)
    # AVE Trajectory: var(0,1,2,3) = var(4,5,6,7) = 5/3 with 1/(T-1); (5/3 + 5/3) / 2 = 5/3
    assert ave["Trajectory"] == pytest.approx(5 / 3)
    assert ave["Pelvis"] == 0.0  # a constant has no variance (the dropped frame 8 would have given it one)
    assert ape["Torso"] == 0.0 and ape_j[0] == 0.0  # Root velocities untouched


def test_ave_sums_the_three_axes_first():
    gt = np.zeros((4, 64))
    gen = np.zeros((4, 64))
    gen[:, 4] = [0.0, 1.0, 2.0, 3.0]  # Torso x
    gen[:, 5] = [0.0, -1.0, -2.0, -3.0]  # Torso y: the sum x + y is constant
    _, ave, _, _ = protocols.code_ape_ave([gt], [gen], window=W)
    assert ave["Torso"] == 0.0
    gen[:, 5] = gen[:, 4]  # now the sum is 0, 2, 4, 6: variance 20/3
    _, ave, _, _ = protocols.code_ape_ave([gt], [gen], window=W)
    assert ave["Torso"] == pytest.approx(20 / 3)


def test_no_whole_window_is_an_error():
    with pytest.raises(ValueError, match="whole window of 4 frames"):
        protocols.code_ape_ave([np.zeros((3, 64))], [np.zeros((3, 64))], window=W)


def test_cee_see_per_window_divided_by_sequences():
    # sequence A: sentence code (2, 0) against the pose codes of its two windows (0, 0) and (2, 2); B: no window
    zs = np.array([[2.0, 0.0], [2.0, 0.0]])
    zp = np.array([[0.0, 0.0], [2.0, 2.0]])
    # CEE: sqrt((4 + 0)/2) + sqrt((0 + 4)/2) = 2 sqrt 2, / 2 sequences
    assert protocols.code_cee(zs, zp, n_sequences=2) == pytest.approx(np.sqrt(2.0))
    # SEE: G_s = [[4, 0], [0, 0]]; window 1: sqrt(16/4) = 2; window 2: G_p = all 4s, diff (0, -4, -4, -4):
    # sqrt(48/4) = 2 sqrt 3. (2 + 2 sqrt 3) / 2
    assert protocols.code_see(zs, zp, n_sequences=2) == pytest.approx(1 + np.sqrt(3.0))
    gt, gen = _case()
    r = protocols.ghosh2021_code_protocol(gt, gen, zs, zp, window=W)
    assert r.cee == pytest.approx(np.sqrt(2.0)) and r.see == pytest.approx(1 + np.sqrt(3.0))
    assert protocols.ghosh2021_code_protocol(gt, gen, window=W).cee == "n/a"


class _Restarting(MotionTextModel):
    """A toy decoder with a hidden state: h starts at 1 on every call, pose += h, then h += 1."""

    def generate_from_text(self, words, lengths, n_frames, initial_pose, frames=None):
        pose, h, out = initial_pose.clone(), 1.0, []
        for _ in range(n_frames):
            pose = pose + h
            h += 1.0
            out.append(pose)
        return torch.stack(out, 1)

    def encode_text(self, words, lengths):
        return (words[:, 0, :2] * 0 + lengths[:, None].float(),)  # the number of words, twice

    def encode_pose(self, features, mask):
        return (features[:, :, :2].mean(1),)


def _ckpt():
    stats = Normalisation(np.zeros(64, np.float32), np.ones(64, np.float32))
    return SimpleNamespace(
        model=_Restarting(),
        normalisation=stats,
        fps=12.5,
        length=LengthPart(None, "", None),
        vocabulary=None,
        metadata={},
        kind="toy",
        trusted=False,
    )


def _words(sentences):
    return [np.ones((len(s.split()), 3), np.float32) for s in sentences]


def test_decoding_restarts_at_every_window():
    first = np.stack([np.zeros(64), np.full(64, 5.0), np.full(64, 10.0)])
    gen = pipeline.evaluation_generator(_ckpt(), _words)
    out = pipeline.generate_windows(gen, ["a b", "c", "d"], [2, 0, 1], first, window=W, batch=2)
    # item 0: window 1 from 0 with h = 1, 2, 3, 4 -> 1, 3, 6, 10; window 2 from 10 with a fresh h -> 11, 13, 16, 20
    # (one pass of 8 frames would continue 15, 21, 28, 36)
    np.testing.assert_allclose(out[0][:, 7], [1, 3, 6, 10, 11, 13, 16, 20])
    assert out[1].shape == (0, 64)
    np.testing.assert_allclose(out[2][:, 0], [11, 13, 16, 20])


def test_pose_codes_per_whole_window():
    feats = np.zeros((9, 64), np.float32)
    feats[:, 0] = np.arange(9)
    items = [
        pipeline.EvalItem(0, "a", "one two three", np.zeros((9, 21, 3)), feats, "single"),
        pipeline.EvalItem(1, "b", "x", np.zeros((3, 21, 3)), feats[:3], "single"),
    ]
    zs, zp = pipeline.encode_window_codes(_ckpt(), _words, items, window=W)
    np.testing.assert_allclose(zp[:, 0], [1.5, 5.5])  # means of frames 0-3 and 4-7; frame 8 and item b unused
    np.testing.assert_allclose(zs, [[3, 3], [3, 3]])  # the sentence code repeated per window
