"""kinetext.data.batches: pairs, padding and masks, crops, the deterministic sharded sampler."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from model_fixtures import synthetic_store, word_features

from kinetext.config import DataConfig
from kinetext.data.batches import BatchSampler, PairDataset, pad_batch
from kinetext.data.store import ClipRecord, DatasetStore


@pytest.fixture(scope="module")
def store(tmp_path_factory):
    return synthetic_store(tmp_path_factory.mktemp("b") / "s", n_train=10, n_val=3, frames=(20, 48))


def test_pad_batch_and_mask():
    b = pad_batch([np.ones((3, 64)), np.ones((5, 64))], [np.ones((2, 7)), np.ones((4, 7))])
    assert b.features.shape == (2, 5, 64) and b.words.shape == (2, 4, 7)
    assert b.mask.tolist() == [[True] * 3 + [False] * 2, [True] * 5]
    assert b.features[0, 3:].abs().sum() == 0 and b.words[0, 2:].abs().sum() == 0
    assert b.lengths.tolist() == [3, 5] and b.word_lengths.tolist() == [2, 4]
    with pytest.raises(ValueError, match="as many motions as sentences"):
        pad_batch([np.ones((3, 64))], [])


def test_items_are_normalised_and_paired_with_their_own_sentence(store):
    ds = PairDataset(store, "train", word_features(), DataConfig(max_frames=1000), seed=0)
    assert len(ds) == 10 and ds.text_dim == 24
    m = ds.motion(0, epoch=0)
    raw = np.asarray(store.clip_features(ds.items[0].clip))
    assert np.allclose(m, (raw - store.stats.mean) / store.stats.std, atol=1e-5)
    for i, it in enumerate(ds.items):
        assert ds.sentences[ds.sentence(i, 0)] in store.clips[it.clip].sentences


def test_whole_mode_crops_randomly_per_epoch_and_deterministically(store):
    ds = PairDataset(store, "train", word_features(), DataConfig(max_frames=16), seed=1)
    a0, a1, again = ds.motion(0, 0), ds.motion(0, 1), ds.motion(0, 0)
    assert a0.shape == (16, 64) and np.array_equal(a0, again)
    assert not np.array_equal(a0, a1)  # clips here are >= 20 frames: a new crop each epoch
    assert ds.lengths().max() == 16


def test_window_mode_matches_the_official_code(store):
    ds = PairDataset(store, "train", word_features(), DataConfig(mode="window", window=16), seed=0)
    frames = [store.clips[i].frames for i in store.split("train")]
    assert len(ds) == sum(f // 16 for f in frames)
    assert all(it.frames == 16 and it.start % 16 == 0 for it in ds.items)
    short = PairDataset(store, "train", word_features(), DataConfig(mode="window", window=40), seed=0)
    assert short.skipped_short == sum(f < 40 for f in frames)


def test_one_sentence_per_clip_mode(tmp_path):
    recs = [ClipRecord(f"c{i}", "x.bvh", [f"sentence {i} {j}" for j in range(5)], "train") for i in range(4)]
    pos = [np.zeros((10, 21, 3), np.float32) for _ in recs]
    feats = [np.random.default_rng(i).normal(size=(10, 64)).astype(np.float32) for i in range(4)]
    cons = [np.zeros((10, 4), np.uint8) for _ in recs]
    st = DatasetStore.write(tmp_path / "s", recs, pos, 12.5, "t", features=feats, contacts=cons)
    every = PairDataset(st, "train", word_features(), DataConfig(sentences="all"))
    one = PairDataset(st, "train", word_features(), DataConfig(sentences="one"))
    assert len(every) == 20 and len(one) == 4
    drawn = {one.sentences[one.sentence(0, e)] for e in range(40)}
    assert drawn == set(recs[0].sentences)  # over epochs, every own sentence is used, no other clip's


def test_sampler_is_deterministic_sharded_and_complete():
    lengths = np.random.default_rng(0).integers(5, 50, size=50)
    s = BatchSampler(lengths, 4, seed=3, bucket_batches=3)
    e0, e0b, e1 = s.epoch_batches(0), s.epoch_batches(0), s.epoch_batches(1)
    assert e0 == e0b and e0 != e1
    assert all(len(b) == 4 for b in e0) and len(e0) == 12  # 50 // 4, the last partial batch dropped
    r0 = BatchSampler(lengths, 4, seed=3, bucket_batches=3, rank=0, world=2).epoch_batches(0)
    r1 = BatchSampler(lengths, 4, seed=3, bucket_batches=3, rank=1, world=2).epoch_batches(0)
    assert len(r0) == len(r1) == 6
    assert not set(sum(r0, [])) & set(sum(r1, []))
    val = BatchSampler(lengths, 4, shuffle=False, drop_last=False)
    assert sorted(sum(val.epoch_batches(0), [])) == list(range(50))
    # bucketing: batches are more uniform in length than random batches
    spread = np.mean([np.ptp(lengths[b]) for b in e0])
    plain = BatchSampler(lengths, 4, seed=3).epoch_batches(0)
    assert spread < np.mean([np.ptp(lengths[b]) for b in plain])


def test_batch_to_device_keeps_values():
    b = pad_batch([np.ones((3, 64))], [np.ones((2, 7))]).to("cpu", torch.float64)
    assert b.features.dtype == torch.float64 and b.lengths.dtype == torch.int64
