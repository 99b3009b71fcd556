"""HumanML3D-processed KIT-ML reader: joints, texts with sub-ranges, split files, errors."""

from __future__ import annotations

import numpy as np
import pytest
from synthetic_data import write_h3d_folder

from kinetext.io.humanml3d import h3d_clips, read_joints, read_splits, read_texts
from kinetext.motion.types import MotionFormatError


def test_folder_reads_into_clips(tmp_path):
    root = write_h3d_folder(tmp_path / "kit")
    splits = read_splits(root)
    assert splits == {"000000": "train", "000001": "train", "000002": "train", "000003": "train",
                      "000004": "val", "000005": "test"}  # fmt: skip
    clips = h3d_clips(root, "000000", "train")
    # the whole motion with its two whole-motion sentences, plus one clip for the 0-1.6 s sentence
    assert [c.id for c in clips] == ["000000", "000000_0"]
    assert clips[0].sentences == ["a person walks in a curve 0", "someone walks 0"]
    assert clips[0].motion.fps == 12.5 and clips[0].motion.frames == 40
    assert clips[1].segment == (0, 20) and clips[1].motion.frames == 20
    np.testing.assert_array_equal(clips[1].motion.positions, clips[0].motion.positions[:20])
    assert clips[1].sentences == ["a person starts walking"]


def test_texts_and_units(tmp_path):
    t = tmp_path / "a.txt"
    t.write_text("a man kicks#a/DET man/NOUN kick/VERB#0.0#0.0\n\nhe turns#he/PRON#1.5#3.0\n")
    texts = read_texts(t)
    assert [x.sentence for x in texts] == ["a man kicks", "he turns"]
    assert texts[0].whole and not texts[1].whole and texts[1].end == 3.0
    t.write_text("no tags here\n")
    with pytest.raises(MotionFormatError, match="line 1: expected 'sentence#tokens#start#end'"):
        read_texts(t)
    # metres are detected and scaled to mm
    p = write_h3d_folder(tmp_path / "m") / "new_joints" / "000001.npy"
    mm = np.load(p)
    np.save(p, mm / 1000.0)
    np.testing.assert_allclose(read_joints(p).positions, mm, rtol=1e-5)


def test_bad_folders(tmp_path):
    root = write_h3d_folder(tmp_path / "kit")
    np.save(root / "new_joints" / "000002.npy", np.zeros((10, 22, 3)))
    with pytest.raises(MotionFormatError, match=r"000002\.npy: expected \(frames, 21, 3\)"):
        h3d_clips(root, "000002", "train")
    (root / "val.txt").write_text("000000\n")
    with pytest.raises(MotionFormatError, match="already in the train split"):
        read_splits(root)
    with pytest.raises(MotionFormatError, match="no split files"):
        read_splits(tmp_path)
