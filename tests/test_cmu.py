"""The CMU reader (kinetext.io.cmu), its corpus (kinetext.data.corpus.cmu) and `prepare --source cmu`, on the real
archive where the test says so (a handful of trials) and on inputs made here."""

from __future__ import annotations

import csv
import json
import shutil

import numpy as np
import pytest
from synthetic_data import bandai_subset

from kinetext.data.corpus import rules
from kinetext.data.corpus.cmu import description_sentences, exclusion, parse_description
from kinetext.data.corpus.measure import forward_vectors, measure
from kinetext.data.prepare import PrepareConfig, _cmu_tables, _load_cmu, prepare
from kinetext.data.store import DatasetStore
from kinetext.io import cmu
from kinetext.motion.checks import check_motion
from kinetext.motion.types import MotionFormatError
from kinetext.skeleton import JOINT_INDEX, KIT

J = JOINT_INDEX
FPS = 12.5


def _load(cmu_dir, tid, annotations=None):
    _cmu_tables.cache_clear()
    cfg = PrepareConfig(source="cmu", input=cmu_dir, out=cmu_dir / "unused", annotations=annotations, progress=False)
    return _load_cmu(str(cmu_dir / "mocap_3djoints" / f"{tid}.npy"), cfg)


# ---- on the real archive ---------------------------------------------------------------------------------------
@pytest.mark.parametrize("tid", ["132_23", "132_24", "132_25"])
def test_hop_on_left_foot_is_on_the_left_foot(cmu_dir, tid):
    clip = _load(cmu_dir, tid)
    assert clip.labels["description"].lower() == "hop on left foot"
    p = clip.positions
    left, right = np.median(p[:, J["LA"], 1]), np.median(p[:, J["RA"], 1])
    assert right - left > 60.0, (left, right)  # the left foot bears the weight, the right one is held up
    # handedness: the facing from hips and shoulders (left minus right, crossed with up) is where the toes point
    toes = p[:, J["LF"], :][:, [0, 2]] - p[:, J["LA"], :][:, [0, 2]]
    toes /= np.linalg.norm(toes, axis=-1, keepdims=True)
    assert (forward_vectors(p) * toes).sum(-1).mean() > 0.8
    # and the label this hop gets names the foot
    (action,) = parse_description(clip.labels["description"])
    assert action.content == "jump" and action.side == "left"


@pytest.mark.parametrize("tid", ["02_01", "07_01", "35_01"])
def test_units_give_a_human_height_and_rigid_bones(cmu_dir, tid):
    clip = _load(cmu_dir, tid)
    p = clip.positions.astype(np.float64)
    head = np.median(p[:, J["BUN"], 1])  # the head joint of a walking adult, floor at 0
    assert 1450.0 < head < 1900.0, head
    femur = np.linalg.norm(p[:, J["LK"]] - p[:, J["LH"]], axis=-1)
    assert 330.0 < femur.mean() < 520.0, femur.mean()
    lengths = KIT.bone_lengths(p)
    var = (lengths.max(0) - lengths.min(0)) / np.maximum(np.median(lengths, 0), 1e-9)
    assert var.max() < 1e-3, dict(zip(KIT.names[1:], var.round(4), strict=True))
    assert check_motion(p, FPS).ok
    assert abs(p[:, [J["LA"], J["LF"], J["RA"], J["RF"]], 1].min()) < 1e-3  # on the floor
    assert clip.labels["capture_fps"] == "120" and clip.labels["fps_source"] == "table"
    # 12 stored frames per second resampled to 12.5
    raw = np.load(cmu_dir / "mocap_3djoints" / f"{tid}.npy")
    assert len(p) == int(np.floor((len(raw) - 1) / 12 * FPS + 1e-9)) + 1


def test_frame_rate_from_kitml_durations(cmu_dir, kitml_annotations):
    trials, _, kit, subj = _cmu_tables(str(cmu_dir), str(kitml_annotations))
    # the table lists subject 141 at 120 fps, but KIT-ML's durations give 60 for every annotated trial of it
    assert trials["141_19"].capture_fps == 120.0 and subj.get(141) == 60.0
    assert 2 not in subj
    fps, why = cmu.trial_fps(trials["141_19"], 120, kit.get("141_19", []), subj.get(141))
    assert fps == 6.0 and why in ("kit-ml duration", "subject's kit-ml durations")
    assert cmu.trial_fps(None, 10, [], None)[0] is None  # not listed: skipped, with the reason
    clip = _load(cmu_dir, "117_01")
    assert "not listed in cmu-trials.csv" in clip.reason


def test_real_trials_meet_their_rules(cmu_dir):
    # a sit, two jumps, a turn in place, a sideways dribble (ground truth the rules were read off)
    cases = {"114_05": "sit", "02_04": "jump", "132_23": "jump", "69_16": "turn", "06_08": "sidestep"}
    for tid, content in cases.items():
        clip = _load(cmu_dir, tid)
        m = measure(clip.positions, FPS)
        assert parse_description(clip.labels["description"])[0].content == content
        assert rules.contradiction(content, m, 1.0) is None, (tid, clip.labels["description"])
    walk = measure(_load(cmu_dir, "02_01").positions, FPS)
    assert rules.contradiction("jump", walk, 1.0) and rules.contradiction("sit", walk, 1.0)
    assert rules.contradiction("walk-up-stairs", walk, 1.0) and rules.contradiction("sidestep", walk, 1.0)


def _subset(cmu_dir, tmp_path, tids):
    dst = tmp_path / "cmu"
    (dst / "mocap_3djoints").mkdir(parents=True)
    for t in tids:
        shutil.copy(cmu_dir / "mocap_3djoints" / f"{t}.npy", dst / "mocap_3djoints" / f"{t}.npy")
    shutil.copy(cmu_dir / "cmu-trials.csv", dst / "cmu-trials.csv")
    shutil.copy(cmu_dir / "pose_clip.csv", dst / "pose_clip.csv")
    return dst


SUBSET = [
    "02_01",
    "02_02",
    "02_03",
    "02_04",
    "07_01",
    "13_01",
    "114_05",
    "69_16",
    "132_23",
    "132_24",
    "35_01",
    "35_02",
    "86_01",
]
SUBSET += ["01_01", "128_03", "128_05", "141_19", "94_09", "104_05", "18_01", "117_01", "141_05", "16_01", "16_08"]


def test_prepare_cmu_subset(cmu_dir, kitml_annotations, tmp_path):
    src = _subset(cmu_dir, tmp_path, SUBSET)
    s = prepare(
        PrepareConfig(
            source="cmu", input=src, out=tmp_path / "store", annotations=kitml_annotations, progress=False, workers=1
        )
    )
    store = DatasetStore.open(tmp_path / "store")
    trials = {c.labels["trial"] for c in store.clips}
    skipped = {x["id"] for x in store.skipped}
    skipped_trials = {i.split("_part")[0] for i in skipped}  # a part of a long trial may be left out on its own
    assert {f"cmu_{t}" for t in SUBSET} == {f"cmu_{t}" for t in trials} | skipped_trials  # kept or reported
    assert all(x["reason"] for x in store.skipped)
    assert {"cmu_104_05", "cmu_117_01", "cmu_18_01"} <= skipped  # empty description, not listed, two people
    # 94_09's description is empty but KIT-ML describes it: kept, with the human sentence
    assert store.record("cmu_94_09").sentences == ["A human dances."]
    for c in store.clips:
        assert c.sentences and c.source == "cmu" and c.labels["content"]
        if "kitml_ids" in c.labels:
            assert c.sentences[0][0].isupper()  # KIT-ML's own sentence, as written
        if c.split != "train":
            assert c.test_sentences
    by_trial: dict[str, set[str]] = {}
    for c in store.clips:
        by_trial.setdefault(c.labels["trial"], set()).add(c.split)
    assert all(len(v) == 1 for v in by_trial.values())  # no trial in two splits
    assert s.clips == len(store)


# ---- descriptions -------------------------------------------------------------------------------------------------
def test_descriptions_become_actions_and_sentences():
    rng = np.random.default_rng(0)
    acts = parse_description("playground - climb, sit, dangle legs, descend")
    assert [a.content for a in acts] == ["climb", "sit", "other"]
    sents = description_sentences(acts, "train", 4, rng)
    assert len(sents) == 4 and all(", then " in s or " and then " in s or "after that" in s for s in sents)
    assert [a.content for a in parse_description("walk, 90-degree left turn")] == ["walk-turn-left"]
    assert [a.content for a in parse_description("Walking up and down stairs")] == [
        "walk-up-stairs",
        "walk-down-stairs",
    ]
    assert [a.content for a in parse_description("SlowWalk")] == ["walk"]
    assert [a.content for a in parse_description("Walk Crouched")] == ["walk"]
    assert parse_description("story") == [] and parse_description("nursery rhyme - cock robin") == []
    assert parse_description("monkey (human subject)")[0].text == "moves like a monkey"
    for d in ("clean", "", "Unknown", "motorcycle", "range of motion", "T-pose", "walk (2 subjects - subject a)"):
        assert exclusion(d), d
    assert exclusion("walk") is None
    for a in ("jump", "sit", "squat", "sidestep", "walk-up-stairs", "turn"):
        assert a in rules.RULED_CMU_CONTENTS


def test_each_part_of_a_long_trial_is_labelled_by_its_own_motion():
    """A 32 s "walk" trial that turns left for its first 16 s and right for the next: two parts, each labelled (and
    phrased) by what it does; a part that stands still fits no walk label and is left out with its reason."""
    from test_corpus_units import make_clip

    from kinetext.data.corpus.cmu import build_corpus
    from kinetext.data.corpus.types import SourceClip
    from kinetext.motion.types import Motion

    left, right = make_clip(200, step_fwd=60, yaw_deg=1.2), make_clip(200, step_fwd=60, yaw_deg=-1.2)
    right[..., [0, 2]] += left[-1, 0, [0, 2]] - right[0, 0, [0, 2]]
    veer, still = make_clip(200, step_fwd=60, yaw_deg=0.5), make_clip(200)
    still[..., [0, 2]] += veer[-1, 0, [0, 2]] - still[0, 0, [0, 2]]
    trials = {"01_01": np.concatenate([left, right]), "01_02": np.concatenate([veer, still])}
    clips = [
        SourceClip(f"cmu_{t}", f"{t}.npy", Motion(p, FPS, t), {"description": "walk", "content": "", "style": "normal"})
        for t, p in trials.items()
    ]
    corpus = build_corpus(clips, seed=0)
    items = {it.id: it for it in corpus.items}
    assert items["cmu_01_01_part1"].labels["content"] == "walk-turn-left"
    assert items["cmu_01_01_part2"].labels["content"] == "walk-turn-right"
    assert all("right" not in s for s in items["cmu_01_01_part1"].sentences)
    assert all("left" not in s for s in items["cmu_01_01_part2"].sentences)
    assert items["cmu_01_02_part1"].labels["content"] == "walk-turn-left"
    assert [(e.id, "this part" in e.reason) for e in corpus.excluded] == [("cmu_01_02_part2", True)]
    splits = {it.id.rsplit("_part", 1)[0]: it.split for it in corpus.items}
    assert all(it.split == splits[it.id.rsplit("_part", 1)[0]] for it in corpus.items)  # parts share their trial's


def test_extra_phrasings_reach_cmu_template_clips_only():
    """`CorpusConfig.extra_phrasings`: a walk (Bandai's verb bank) and a jump (CMU's own) get more training
    sentences from the extra bank; their own sentences, held-out phrasings and splits stay as they were."""
    from test_corpus_units import make_clip

    from kinetext.data.corpus.cmu import build_corpus
    from kinetext.data.corpus.extra_phrases import held_out_words
    from kinetext.data.corpus.types import CorpusConfig, SourceClip
    from kinetext.motion.types import Motion

    walk = make_clip(100, step_fwd=60)
    jump = make_clip(40)
    jump[15:22, :, 1] += np.array([60, 140, 200, 220, 190, 120, 50], np.float32)[:, None]
    labels = {"content": "", "style": "normal"}
    clips = [
        SourceClip(f"cmu_01_0{k}", f"01_0{k}.npy", Motion(p, FPS, f"01_0{k}"), {"description": d, **labels})
        for k, (d, p) in enumerate((("walk", walk), ("jump", jump)), 1)
    ]
    plain, more = build_corpus(clips, seed=0), build_corpus(clips, seed=0, config=CorpusConfig(extra_phrasings=3))
    assert [it.labels["content"] for it in plain.items] == ["walk", "jump"]
    for a, b in zip(plain.items, more.items, strict=True):
        assert (a.split, a.test_sentences, a.sentences) == (b.split, b.test_sentences, b.sentences[: len(a.sentences)])
        new = b.sentences[len(a.sentences) :]
        assert len(new) == 3 and not {w for x in new for w in x.replace(",", "").split()} & held_out_words()


# ---- malformed inputs -----------------------------------------------------------------------------------------
def _write_table(path, rows, header=("Subject", "Trial #", "Motion Description", "framerate")):
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(header)
        w.writerows(rows)
    return path


def test_malformed_table_rows_are_one_line_errors(tmp_path):
    ok = cmu.read_trials(_write_table(tmp_path / "a.csv", [[1, 2, "walk", 120], [3, 4, "run", ""]]))
    assert ok["01_02"].capture_fps == 120.0 and ok["03_04"].capture_fps is None
    with pytest.raises(MotionFormatError, match=r"line 2: framerate '90' is not one of 60, 120"):
        cmu.read_trials(_write_table(tmp_path / "b.csv", [[1, 2, "walk", 90]]))
    with pytest.raises(MotionFormatError, match=r"line 3: Subject/Trial # must be whole numbers"):
        cmu.read_trials(_write_table(tmp_path / "c.csv", [[1, 2, "walk", 120], ["x", 2, "walk", 120]]))
    with pytest.raises(MotionFormatError, match=r"line 3: trial 01_02 listed twice"):
        cmu.read_trials(_write_table(tmp_path / "d.csv", [[1, 2, "walk", 120], [1, 2, "run", 120]]))
    with pytest.raises(MotionFormatError, match=r"header lacks column\(s\) \['framerate'\]"):
        cmu.read_trials(_write_table(tmp_path / "e.csv", [[1, 2, "w"]], ("Subject", "Trial #", "Motion Description")))
    with pytest.raises(FileNotFoundError, match="CMU trial table not found"):
        cmu.read_trials(tmp_path / "missing.csv")


def test_malformed_joint_files_and_annotations(tmp_path):
    np.save(tmp_path / "shape.npy", np.zeros((5, 19, 3), np.float32))
    with pytest.raises(MotionFormatError, match=r"shape.npy: shape \(5, 19, 3\), expected \(frames, 20, 3\)"):
        cmu.read_joints(tmp_path / "shape.npy")
    a = np.zeros((5, 20, 3), np.float32)
    a[3, 2, 1] = np.nan
    np.save(tmp_path / "nan.npy", a)
    with pytest.raises(MotionFormatError, match="frame 3: non-finite value"):
        cmu.read_joints(tmp_path / "nan.npy")
    (tmp_path / "junk.npy").write_bytes(b"not numpy")
    with pytest.raises(MotionFormatError, match="not a readable .npy array"):
        cmu.read_joints(tmp_path / "junk.npy")
    (tmp_path / "ann.json").write_text('{"1": {"path": "CMU/1/1_2_poses", "duration": 1}}')
    with pytest.raises(MotionFormatError, match=r"id 1: field 'annotations' must be a list"):
        cmu.read_kitml_cmu(tmp_path / "ann.json")
    (tmp_path / "ann2.json").write_text('{"1": {"path": "CMU/1/walk_poses", "duration": 1, "annotations": []}}')
    with pytest.raises(MotionFormatError, match="does not name a CMU trial"):
        cmu.read_kitml_cmu(tmp_path / "ann2.json")
    (tmp_path / "ann3.json").write_text("[1, 2")
    with pytest.raises(MotionFormatError, match="line 1: invalid JSON"):
        cmu.read_kitml_cmu(tmp_path / "ann3.json")


def test_a_broken_trial_is_skipped_with_its_reason(tmp_path):
    src = tmp_path / "cmu"
    (src / "mocap_3djoints").mkdir(parents=True)
    _write_table(src / "cmu-trials.csv", [[1, 1, "walk", 120], [1, 2, "walk", 120]])
    np.save(src / "mocap_3djoints" / "01_01.npy", np.zeros((4, 18, 3), np.float32))
    (src / "mocap_3djoints" / "01_02.npy").write_bytes(b"x")
    with pytest.raises(ValueError, match="no clip passed reading") as e:
        prepare(PrepareConfig(source="cmu", input=src, out=tmp_path / "o", progress=False, workers=1))
    assert "cmu_01_01" in str(e.value) and "expected (frames, 20, 3)" in str(e.value)
    with pytest.raises(FileNotFoundError, match="no cmu-trials.csv"):
        prepare(PrepareConfig(source="cmu", input=tmp_path, out=tmp_path / "o", progress=False))


def test_kitml_layout_reader(tmp_path):
    ann = {
        "00002": {
            "path": "CMU/02/02_01_poses",
            "duration": 2.9,
            "annotations": [{"text": " A  man walks. ", "start": 0, "end": 2.9}],
        },
        "00003": {"path": "KIT/3/x", "duration": 1.0, "annotations": [{"text": "b", "start": 0, "end": 1}]},
    }
    (tmp_path / "a.json").write_text(json.dumps(ann))
    out = cmu.read_kitml_cmu(tmp_path / "a.json")
    assert list(out) == ["02_01"] and out["02_01"][0].text == "A man walks." and out["02_01"][0].kit_id == "00002"


# ---- several sources in one store ----------------------------------------------------------------------------
def _check_combined(out, sources):
    from kinetext.data.store import compute_stats

    store = DatasetStore.open(out)
    assert store.source == ",".join(sources)
    raw = json.loads((out / "index.json").read_text())
    assert all(c["source"] in sources for c in raw["clips"])  # every item says where it comes from
    assert {c.source for c in store.clips} == set(sources) == set(raw["sources"])
    # no source clip in two splits (compositions are made of their split's clips)
    split_of: dict[str, set[str]] = {}
    for c in store.clips:
        for sid in c.source_ids:
            split_of.setdefault(sid.rsplit("_part", 1)[0], set()).add("test" if c.split == "test_novel" else c.split)
    assert all(len(v) == 1 for v in split_of.values()), {k: v for k, v in split_of.items() if len(v) > 1}
    # statistics from the combined training split
    assert {store.clips[i].source for i in store.split("train")} == set(sources)
    rows = np.concatenate([np.arange(c.start, c.start + c.frames) for c in store.clips if c.split == "train"])
    ref = compute_stats(np.asarray(store.features), rows)
    np.testing.assert_allclose(store.stats.mean, ref.mean, rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(store.stats.std, ref.std, rtol=1e-6, atol=1e-6)
    # the human-sentence split: CMU trials only, KIT-ML's sentences as the test phrasings
    kitml = [store.clips[i] for i in store.split("test_kitml")]
    assert kitml and all(c.source == "cmu" and "kitml_ids" in c.labels for c in kitml)
    assert all(c.test_sentences == c.sentences and c.sentences[0][0].isupper() for c in kitml)
    return store


def _cmu_with_kitml(cmu_dir, kitml_annotations, tmp_path):
    kit_trials = [t for t in sorted(cmu.read_kitml_cmu(kitml_annotations))[:12]]
    return _subset(
        cmu_dir, tmp_path, SUBSET + [t for t in kit_trials if (cmu_dir / "mocap_3djoints" / f"{t}.npy").exists()]
    )


def test_two_sources_in_one_store(cmu_dir, kitml_annotations, tmp_path, capsys):
    from synthetic_data import write_kitml_folder

    from kinetext.cli import main

    kit_src = write_kitml_folder(tmp_path / "kit", n=4, frames=60)
    cmu_src = _cmu_with_kitml(cmu_dir, kitml_annotations, tmp_path)
    out = tmp_path / "store"
    args = ["prepare", "--source", "kitml,cmu", "--input", str(kit_src), "--input", str(cmu_src)]
    args += ["--annotations", str(kitml_annotations), "--out", str(out), "--no-progress", "--workers", "1"]
    assert main(args) == 0
    assert "kinetext prepare --source kitml,cmu" in capsys.readouterr().out
    _check_combined(out, ("kitml", "cmu"))
    with pytest.raises(ValueError, match="comes from both"):
        from kinetext.data.prepare import prepare_many

        cfg = PrepareConfig(source="cmu", input=cmu_src, out=tmp_path / "o2", progress=False, workers=1)
        prepare_many([cfg, cfg])
    assert main(["prepare", "--source", "kitml,cmu", "--input", str(kit_src), "--out", str(out)]) == 1
    assert "2 source(s) but 1 --input" in capsys.readouterr().err


@pytest.mark.slow
def test_bandai_and_cmu_in_one_store(bandai_dir, cmu_dir, kitml_annotations, tmp_path):
    from kinetext.data.prepare import prepare_many

    bandai_subset(bandai_dir, tmp_path / "bandai", 60)
    cmu_src = _cmu_with_kitml(cmu_dir, kitml_annotations, tmp_path)
    common = {"out": tmp_path / "store", "progress": False, "workers": 2}
    s = prepare_many(
        [
            PrepareConfig(source="bandai", input=tmp_path / "bandai", **common),
            PrepareConfig(source="cmu", input=cmu_src, annotations=kitml_annotations, **common),
        ]
    )
    assert s.source == "bandai,cmu"
    store = _check_combined(tmp_path / "store", ("bandai", "cmu"))
    assert any(c.kind != "single" for c in store.clips if c.source == "bandai")


# ---- the new rules on made-up measurements ---------------------------------------------------------------------
def _m(**kw):
    from dataclasses import replace

    p = np.zeros((25, 21, 3))
    p[:, :, 1] = np.linspace(0, 1000, 21)[None]
    p[:, J["LH"], 0], p[:, J["RH"], 0] = 100.0, -100.0
    p[:, J["LS"], 0], p[:, J["RS"], 0] = 150.0, -150.0
    return replace(measure(p, FPS), **kw)


@pytest.mark.parametrize(
    ("content", "good", "bad"),
    [
        ("jump", {"root_rise_mm": 120.0}, {"root_rise_mm": 30.0}),
        ("sit", {"root_drop_mm": 400.0}, {"root_drop_mm": 100.0}),
        ("squat", {"root_drop_mm": 250.0}, {"root_drop_mm": 150.0}),
        ("walk-up-stairs", {"vertical_travel_mm": 400.0}, {"vertical_travel_mm": -400.0}),
        ("walk-down-stairs", {"vertical_travel_mm": -400.0}, {"vertical_travel_mm": 20.0}),
        (
            "sidestep",
            {"lateral_path_mm": 900.0, "forward_path_mm": 200.0},
            {"lateral_path_mm": 900.0, "forward_path_mm": 1200.0},
        ),
        ("turn", {"max_abs_heading_deg": 90.0}, {"max_abs_heading_deg": 20.0}),
    ],
)
def test_cmu_rules_pass_and_fail(content, good, bad):
    assert rules.has_rule(content)
    assert rules.contradiction(content, _m(**good), 1.0) is None
    assert content.split("-")[0] in rules.contradiction(content, _m(**bad), 1.0)
    assert "too short" in rules.contradiction(content, _m(seconds=0.5, **good), 1.0)


def test_unruled_contents_are_not_judged_and_kick_needs_a_lift():
    for c in ("other", "dance", "climb", "stretch"):
        assert not rules.has_rule(c) and rules.contradiction(c, _m(), 1.0) is None
    assert "unknown content" in rules.contradiction("fly", _m(), 1.0)
    kick = {"pose_motion_mm": 200.0, "net_mm": 100.0}
    assert rules.contradiction("kick", _m(foot_lift_mm=600.0, **kick), 1.0) is None
    assert "no ankle gets higher" in rules.contradiction("kick", _m(foot_lift_mm=150.0, **kick), 1.0)
    # the new numbers stay out of as_dict() (Bandai's skipped.json keeps its fields), in with full=True
    assert "root_rise_mm" not in _m().as_dict() and "root_rise_mm" in _m().as_dict(full=True)
