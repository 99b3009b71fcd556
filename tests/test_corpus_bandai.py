"""The Bandai-Namco corpus on real clips (a subset: the first 2 clips of every dataset/content/style label)."""

from __future__ import annotations

import itertools
import json
import re

import numpy as np
import pytest

from kinetext.data.corpus import compose, rules
from kinetext.data.corpus.bandai import build_corpus, clip_labels, find_bvh_files, load_source_clips
from kinetext.data.corpus.measure import headings, measure
from kinetext.data.corpus.types import CorpusConfig

FPS = 12.5
CONFIG = CorpusConfig(
    n_sequential=40,
    n_superimposed=24,
    n_test_novel_sequential=16,
    n_test_novel_superimposed=10,
    novel_style_min_clips=2,
)


@pytest.fixture(scope="module")
def clips(bandai_dir):
    return load_source_clips(bandai_dir, FPS, limit_per_label=2)


@pytest.fixture(scope="module")
def corpus(clips):
    return build_corpus(clips, seed=11, config=CONFIG)


def test_labels_come_from_json_and_cfg(bandai_dir, tmp_path):
    files = find_bvh_files(bandai_dir)
    assert len(files) == 3076
    f = next(p for p in files if p.name == "dataset-2_wave-left-hand_elderly_001.bvh")
    assert clip_labels(f) == {"dataset": "2", "content": "wave-left-hand", "style": "elderly"}
    bad = tmp_path / "Bandai-Namco-Research-Motiondataset-9"
    (bad / "data").mkdir(parents=True)
    (bad / "cfg").mkdir()
    (bad / "cfg" / "content_label.txt").write_text("dataset-9_walk\n")
    (bad / "cfg" / "style_label.txt").write_text("dataset-9_happy\n")
    (bad / "data" / "x.json").write_text(json.dumps({"content": 3, "style": 0}))
    with pytest.raises(ValueError, match="'content' = 3"):
        clip_labels(bad / "data" / "x.bvh")


def test_every_kept_clip_has_sentences_whose_direction_words_match_its_motion(clips, corpus):
    singles = [i for i in corpus if i.kind == "single"]
    kept_sources = {i.source_ids[0].split("_part")[0] for i in singles}
    assert kept_sources | {e.id for e in corpus.excluded} == {c.id for c in clips}
    for item in singles:
        assert len(item.sentences) == CONFIG.phrasings_per_clip
        content = item.labels["content"]
        m = measure(item.positions, FPS)
        for s in item.sentences + item.test_sentences:
            assert re.fullmatch(r"[a-z ,]+", s), s
            if content in rules.LOCOMOTION:
                if re.search(r"\b(backward|backwards|in reverse|back at)\b", s):
                    assert m.forward_mm < 0, (item.id, s)
                if re.search(r"\b(forward|forwards|ahead)\b", s):
                    assert m.forward_mm > 0, (item.id, s)
                lefty = re.search(r"\bleft|leftwards\b", s) is not None
                righty = re.search(r"\bright|rightwards\b", s) is not None
                if lefty:
                    assert m.left_mm > 0 or m.heading_change_deg > rules.TURN_DEG, (item.id, s)
                if righty:
                    assert m.left_mm < 0 or m.heading_change_deg < -rules.TURN_DEG, (item.id, s)
                if re.search(r"\b(turn|turns|turning|curve|veers)\b", s):
                    assert abs(m.heading_change_deg) >= rules.TURN_DEG, (item.id, s)
            if content in rules.HAND_ACTIONS:
                if re.search(r"\bleft (hand|arm)\b", s):
                    assert m.left_hand_mm > 2 * m.right_hand_mm, (item.id, s)
                if re.search(r"\bright (hand|arm)\b", s):
                    assert m.right_hand_mm > 2 * m.left_hand_mm, (item.id, s)
                if re.search(r"\bboth (hands|arms)\b", s):
                    assert min(m.left_hand_mm, m.right_hand_mm) >= 0.5 * max(m.left_hand_mm, m.right_hand_mm)
    # every content label has at least 5 distinct training phrasings over its clips
    by_content: dict[str, set[str]] = {}
    for item in singles:
        by_content.setdefault(item.labels["content"], set()).update(item.sentences)
    assert all(len(v) >= 5 for v in by_content.values())


def test_contradicting_clips_are_excluded_with_their_measurement(clips):
    walk = next(c for c in clips if c.labels["content"] == "walk")
    frozen = type(walk.motion)(np.repeat(walk.motion.positions[:1], 40, axis=0), FPS, "frozen")
    bad = type(walk)("frozen_walk", "frozen.bvh", frozen, dict(walk.labels))
    left = next(c for c in clips if c.labels["content"] == "raise-up-left-hand")
    mirrored = type(left)("mislabelled", "m.bvh", left.motion, {**left.labels, "content": "raise-up-right-hand"})
    c = build_corpus([walk, bad, mirrored], seed=0, config=CorpusConfig(n_sequential=0, n_superimposed=0))
    reasons = {e.id: e for e in c.excluded}
    assert set(reasons) == {"frozen_walk", "mislabelled"}
    assert "static" in reasons["frozen_walk"].reason and reasons["frozen_walk"].measurements["pose_motion_mm"] == 0
    assert "moving hand is left" in reasons["mislabelled"].reason
    assert reasons["mislabelled"].measurements["left_hand_mm"] > 500


def test_splits_are_disjoint_by_source_clip(corpus):
    ids = corpus.split_ids
    for a, b in itertools.combinations(ids, 2):
        assert not set(ids[a]) & set(ids[b]), (a, b)
    n = {s: len(v) for s, v in ids.items()}
    pool = n["train"] + n["val"] + n["test"]
    # stratified by (dataset, content): the ratios hold up to rounding within each small group
    assert abs(n["train"] / pool - 0.6) < 0.03 and abs(n["val"] / pool - 0.2) < 0.03
    split_of = {cid: s for s, v in ids.items() for cid in v}
    groups: dict[tuple[str, str], set[str]] = {}
    for item in corpus:
        if item.kind == "single" and item.split != "test_novel":
            groups.setdefault((item.labels["dataset"], item.labels["content"]), set()).add(item.split)
    assert all("train" in g for g in groups.values())
    for item in corpus:
        sources = {split_of[sid.split("_part")[0]] for sid in item.source_ids}
        assert len(sources) == 1, item.id  # a composition uses clips of a single split only
        src = sources.pop()
        assert src == item.split or (item.split == "test_novel" and src == "test" and item.synthesised), item.id
    train = [i for i in corpus if i.split == "train"]
    assert all(not i.test_sentences for i in train)
    held = [i for i in corpus if i.split != "train"]
    assert all(len(i.test_sentences) >= 1 for i in held)
    train_sentences = {s for i in train for s in i.sentences}
    assert not train_sentences & {s for i in held for s in i.test_sentences}


def _seam_steps(positions: np.ndarray, s: int) -> tuple[float, float, float, float]:
    p = positions.astype(np.float64)
    steps = np.linalg.norm(np.diff(p[:, 0, [0, 2]], axis=0), axis=1)
    dh = np.abs(np.diff(np.degrees(headings(p))))
    near = np.r_[max(0, s - 4) : s - 1, s : min(len(steps), s + 3)]
    return steps[s - 1], steps[near].max(), dh[s - 1], dh[near].max()


def test_compositions_are_continuous_at_the_seams_and_record_segments(corpus):
    seqs = [i for i in corpus if i.kind == "sequential"]
    sups = [i for i in corpus if i.kind == "superimposed"]
    assert len([i for i in seqs if i.split == "train"]) == CONFIG.n_sequential
    assert len([i for i in sups if i.split == "train"]) == CONFIG.n_superimposed
    for item in seqs:
        assert item.synthesised and 2 <= len(item.segments) <= 3
        assert item.segments[0]["start"] == 0 and item.segments[-1]["end"] == item.frames
        for prev, nxt in itertools.pairwise(item.segments):
            assert prev["end"] == nxt["start"]
            root, root_near, head, head_near = _seam_steps(item.positions, nxt["start"])
            assert root <= root_near + compose.SEAM_ROOT_TOL_MM, item.id
            assert head <= head_near + compose.SEAM_HEADING_TOL_DEG, item.id
        assert all(seg["sentence"] for seg in item.segments)
    for item in sups:
        assert item.synthesised and {s["stream"] for s in item.segments} == {"lower", "upper"}
        assert all(s["start"] == 0 and s["end"] == item.frames for s in item.segments)
        assert re.search(
            r"\bwhile\b|same time|simultaneously|along the way", " ".join(item.sentences + item.test_sentences)
        )


def _content_pairs(item) -> set[frozenset[str]]:
    if item.kind == "superimposed":
        return {frozenset((item.labels["lower_content"], item.labels["upper_content"]))}
    seq = item.labels["content"].split(">")
    return {frozenset(p) for p in itertools.combinations(seq, 2) if p[0] != p[1]}


def _content_styles(item) -> set[tuple[str, str]]:
    if item.kind == "single":
        return {(item.labels["content"], item.labels["style"])}
    if item.kind == "superimposed":
        return {
            (item.labels["lower_content"], item.labels["style"]),
            (item.labels["upper_content"], item.labels["upper_style"]),
        }
    contents = item.labels["content"].split(">")
    styles = item.labels["style"].split(">")
    return set(zip(contents, styles * len(contents) if len(styles) == 1 else styles, strict=False))


def test_novel_combination_split_shares_no_pair_with_training(corpus):
    action = {frozenset(p) for p in corpus.novel_pairs["action_action"]}
    style = {tuple(p) for p in corpus.novel_pairs["action_style"]}
    assert len(action) == CONFIG.n_novel_action_pairs and len(style) >= 1
    train = [i for i in corpus if i.split == "train"]
    for item in train:
        assert not _content_pairs(item) & action, item.id
        assert not _content_styles(item) & style, item.id
    novel = [i for i in corpus if i.split == "test_novel"]
    assert {i.kind for i in novel} == {"single", "sequential", "superimposed"}
    for item in novel:
        if item.kind == "single":
            assert _content_styles(item) <= style
        else:
            assert _content_pairs(item) & action, item.id
    # each held-out action and style is still seen in training, in other combinations
    train_contents = {c for i in train for c, _ in _content_styles(i)}
    train_styles = {s for i in train for _, s in _content_styles(i)}
    assert {c for p in action for c in p} <= train_contents
    assert {c for c, _ in style} <= train_contents and {s for _, s in style} <= train_styles


def test_same_seed_gives_the_same_corpus(clips, corpus):
    again = build_corpus(list(reversed(clips)), seed=11, config=CONFIG)
    assert [(i.id, i.split, i.sentences, i.test_sentences, i.segments) for i in corpus] == [
        (i.id, i.split, i.sentences, i.test_sentences, i.segments) for i in again
    ]
    assert all(np.array_equal(a.positions, b.positions) for a, b in zip(corpus, again, strict=True))
    other = build_corpus(clips, seed=12, config=CONFIG)
    assert other.split_ids != corpus.split_ids


def test_extra_phrasings_add_training_sentences_and_change_nothing_else(clips, corpus):
    from kinetext.data.corpus.extra_phrases import held_out_words

    more = build_corpus(clips, seed=11, config=CorpusConfig(**{**CONFIG.__dict__, "extra_phrasings": 4}))
    assert more.split_ids == corpus.split_ids
    added = 0
    for a, b in zip(corpus, more, strict=True):
        assert (a.id, a.split, a.test_sentences, a.segments[1:]) == (b.id, b.split, b.test_sentences, b.segments[1:])
        assert b.sentences[: len(a.sentences)] == a.sentences  # the corpus's own draws, unchanged
        new = b.sentences[len(a.sentences) :]
        assert a.kind == "single" or not new  # compositions keep their sentences
        added += len(new)
        for s in new:  # grammatical words only, and none of the words the held-out phrasings test
            assert re.fullmatch(r"[a-z]+( [a-z]+|, [a-z]+)*", s)
            assert not set(s.replace(",", "").split()) & held_out_words()
            assert s not in a.sentences
    singles = sum(i.kind == "single" for i in corpus)
    assert added >= 3 * singles  # about four more per single clip (fewer only where the bank has fewer)
