"""The dataset store (write/open, stats from train only, memory maps, atomic replace) and seeded splits."""

from __future__ import annotations

import json

import numpy as np
import pytest
from synthetic_motion import walking_turning

from kinetext.data.splits import assign_splits, split_counts
from kinetext.data.store import ClipRecord, DatasetStore, StoreFormatError
from kinetext.motion.representation import from_features, initial_state


def _clips(n: int = 5):
    recs, pos = [], []
    for i in range(n):
        p = walking_turning(20 + i)
        p[..., 1] -= p[..., 1].min()
        recs.append(ClipRecord(id=f"c{i}", source_file=f"c{i}.bvh", sentences=[f"walk {i}"],
                               split="train" if i < 3 else "test", labels={"content": "walk"}))  # fmt: skip
        pos.append(p * (1 + i))  # train and test differ in scale, so their statistics differ
    return recs, pos


def test_write_open_roundtrip(tmp_path):
    recs, pos = _clips()
    store = DatasetStore.write(
        tmp_path / "s", recs, pos, fps=12.5, source="synthetic", skipped=[{"id": "x", "reason": "r"}]
    )
    again = DatasetStore.open(tmp_path / "s")
    assert len(again) == 5 and again.fps == 12.5 and again.source == "synthetic"
    assert isinstance(again.features, np.memmap) and isinstance(again.positions, np.memmap)
    assert again.skipped == [{"id": "x", "reason": "r"}]
    assert [c.frames for c in again.clips] == [20, 21, 22, 23, 24]
    assert again.clips[1].start == 20 and again.record("c1").labels == {"content": "walk"}
    np.testing.assert_array_equal(again.clip_positions("c3"), pos[3])
    assert again.clip_contacts(2).shape == (22, 4)
    assert again.split("train") == [0, 1, 2] and again.split("test") == [3, 4] and again.split("val") == []
    # features invert to the stored positions
    p = again.clip_positions(4)
    np.testing.assert_allclose(from_features(again.clip_features(4), *initial_state(p)), p, atol=0.05)
    # statistics from the train clips only
    train = np.concatenate([store.clip_features(i) for i in store.split("train")])
    np.testing.assert_allclose(again.stats.mean, train.mean(0), rtol=1e-4, atol=1e-3)
    assert again.stats.split == "train"
    assert (again.stats.std > 0).all()
    z = again.normalise(again.clip_features(0))
    np.testing.assert_allclose(again.denormalise(z), again.clip_features(0), atol=1e-2)


def test_overwrite_is_atomic_and_leaves_no_temp(tmp_path):
    recs, pos = _clips()
    DatasetStore.write(tmp_path / "s", recs, pos, fps=12.5, source="a")
    DatasetStore.write(tmp_path / "s", recs[:2], pos[:2], fps=12.5, source="b")
    assert len(DatasetStore.open(tmp_path / "s")) == 2
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s"]
    (tmp_path / "other").mkdir()
    (tmp_path / "other" / "keep.txt").write_text("x")
    with pytest.raises(FileExistsError, match="not a dataset store"):
        DatasetStore.write(tmp_path / "other", recs, pos, fps=12.5, source="a")
    assert (tmp_path / "other" / "keep.txt").exists()


def test_stats_fall_back_to_all_without_train(tmp_path):
    recs, pos = _clips(2)
    for r in recs:
        r.split = "val"
    assert DatasetStore.write(tmp_path / "s", recs, pos, fps=12.5, source="a").stats.split == "all"


def test_bad_input_and_bad_store(tmp_path):
    recs, pos = _clips(2)
    recs[1].split = "holdout"
    with pytest.raises(ValueError, match="split must be"):
        DatasetStore.write(tmp_path / "s", recs, pos, fps=12.5, source="a")
    recs[1].split, recs[1].id = "train", "c0"
    with pytest.raises(ValueError, match="duplicate clip id"):
        DatasetStore.write(tmp_path / "s", recs, pos, fps=12.5, source="a")
    with pytest.raises(StoreFormatError, match="no index.json"):
        DatasetStore.open(tmp_path)
    recs, pos = _clips(2)
    DatasetStore.write(tmp_path / "s", recs, pos, fps=12.5, source="a")
    idx = json.loads((tmp_path / "s" / "index.json").read_text())
    idx["clips"][1]["frames"] = 10_000
    (tmp_path / "s" / "index.json").write_text(json.dumps(idx))
    with pytest.raises(StoreFormatError, match="out of"):
        DatasetStore.open(tmp_path / "s")


def test_splits_seeded_disjoint_and_proportional():
    ids = [f"clip{i:04d}" for i in range(1000)]
    a = assign_splits(ids, seed=3)
    assert a == assign_splits(reversed(ids), seed=3)  # order does not matter
    assert a != assign_splits(ids, seed=4)
    counts = {s: sum(v == s for v in a.values()) for s in ("train", "val", "test")}
    assert counts == {"train": 600, "val": 200, "test": 200}
    assert split_counts(7) == [4, 2, 1] and sum(split_counts(3076)) == 3076
    with pytest.raises(ValueError):
        split_counts(5, (0.5, -0.5))
