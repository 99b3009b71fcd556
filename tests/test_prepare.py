"""`kinetext prepare` end to end: synthetic KIT-ML and HumanML3D folders, a real Bandai subset, and reporting."""

from __future__ import annotations

import json

import numpy as np
import pytest
from synthetic_data import bandai_subset, write_h3d_folder, write_kitml_folder

from kinetext.cli import main
from kinetext.data.prepare import PrepareConfig, prepare
from kinetext.data.store import DatasetStore
from kinetext.motion.representation import from_features, initial_state


def test_kitml_folder_prepared_with_bad_clips_reported(tmp_path, capsys):
    src = write_kitml_folder(tmp_path / "kit", n=6)
    (src / "00003_annotations.json").write_text("[]")  # no annotations: skipped with that reason
    text = (src / "00004_mmm.xml").read_text()
    (src / "00004_mmm.xml").write_text(text.replace("<RootPosition>", "<RootPosition>nan ", 1))
    rc = main(["prepare", "--source", "kitml", "--input", str(src), "--out", str(tmp_path / "store"), "--no-progress"])
    assert rc == 0
    out = capsys.readouterr().out
    assert "clips 4" in out and "skipped 2" in out
    assert "00003" in out and "no annotations" in out and "00004" in out and "RootPosition" in out
    store = DatasetStore.open(tmp_path / "store")
    assert store.fps == 12.5 and store.source == "kitml" and len(store) == 4
    assert {c.split for c in store.clips} <= {"train", "val", "test"}
    c = store.record("00001")
    assert c.sentences == ["A person walks forward 0."] and c.frames == (120 - 1) // 8 + 1
    p = store.clip_positions("00001")
    assert p[..., 1].min() == pytest.approx(0, abs=1e-3)  # on the floor
    # walking forward at 1 m/s along MMM +y: forward in the local frame, 80 mm per 12.5 Hz frame
    np.testing.assert_allclose(store.clip_features("00001")[:, 62], 80, atol=1)
    np.testing.assert_allclose(from_features(store.clip_features(0), *initial_state(p)), p, atol=0.05)
    skipped = json.loads((tmp_path / "store" / "skipped.json").read_text())
    assert sorted(s["id"] for s in skipped) == ["00003", "00004"]


def test_h3d_folder_keeps_its_splits(tmp_path):
    src = write_h3d_folder(tmp_path / "h3d", n=6)
    s = prepare(PrepareConfig(source="kitml-h3d", input=src, out=tmp_path / "store", progress=False, workers=1))
    assert s.clips == 7 and s.skipped == [] and s.splits == {"test": 1, "train": 5, "val": 1}
    store = DatasetStore.open(tmp_path / "store")
    assert store.record("000004").split == "val" and store.record("000000_0").split == "train"
    assert store.stats.split == "train"
    train = np.concatenate([store.clip_features(i) for i in store.split("train")])
    np.testing.assert_allclose(store.stats.mean, train.mean(0), rtol=1e-3, atol=1e-2)
    assert s.frames == sum(c.frames for c in store.clips)
    assert s.hours == pytest.approx(s.frames / 12.5 / 3600)


def test_failing_checks_are_reported_not_dropped(tmp_path):
    src = write_h3d_folder(tmp_path / "h3d", n=6)
    p = np.load(src / "new_joints" / "000001.npy")
    p[10:, 20] += np.array([0.0, 0.0, 400.0], np.float32)  # the right toe tip flies off: bone length changes
    np.save(src / "new_joints" / "000001.npy", p)
    s = prepare(PrepareConfig(source="kitml-h3d", input=src, out=tmp_path / "store", progress=False, workers=2))
    assert [x["id"] for x in s.skipped] == ["000001"]
    assert "bone to RF varies" in s.skipped[0]["reason"] and s.skipped[0]["max_bone_variation"] > 0.5
    assert "000001" in s.format() and s.clips == 6


def test_bad_input_is_a_one_line_error(tmp_path, capsys):
    (tmp_path / "empty").mkdir()
    rc = main(["prepare", "--source", "bandai", "--input", str(tmp_path / "empty"), "--out", str(tmp_path / "o")])
    assert rc == 1
    assert "no Bandai BVH files" in capsys.readouterr().err
    with pytest.raises(FileNotFoundError, match="MMM reference model"):
        prepare(PrepareConfig(source="kitml", input=tmp_path / "empty", out=tmp_path / "o"))


def test_bandai_subset_end_to_end(bandai_dir, tmp_path):
    # every 12th clip of both datasets (with their labels and cfg), through the real corpus builder
    bandai_subset(bandai_dir, tmp_path / "in", 12)
    n_files = len(list((tmp_path / "in").rglob("*.bvh")))
    s = prepare(PrepareConfig(source="bandai", input=tmp_path / "in", out=tmp_path / "store", progress=False))
    store = DatasetStore.open(tmp_path / "store")
    assert s.source_files == n_files and len(store) == s.clips > 0
    singles = [c for c in store.clips if c.kind == "single"]
    kept_sources = {sid for c in singles for sid in c.source_ids}
    skipped = {x["id"] for x in store.skipped}
    # every source clip is either in the store or reported with a reason
    all_ids = {f.stem for f in (tmp_path / "in").rglob("*.bvh")}
    assert all_ids <= kept_sources | skipped | {sid.rsplit("_part", 1)[0] for sid in kept_sources}
    assert all(x["reason"] for x in store.skipped)
    for c in singles[:20]:
        assert c.sentences and {"content", "style"} <= set(c.labels)
        p = store.clip_positions(c.id)
        np.testing.assert_allclose(from_features(store.clip_features(c.id), *initial_state(p)), p, atol=1.0)
    assert store.meta["summary"]["clips"] == s.clips
