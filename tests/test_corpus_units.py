"""Corpus building blocks on synthetic skeletons: measurements, label rules, compositions, sentences."""

from __future__ import annotations

import numpy as np
import pytest

from kinetext.data.corpus import compose, rules, sentences
from kinetext.data.corpus.bandai import build_corpus
from kinetext.data.corpus.measure import headings, measure
from kinetext.data.corpus.types import CorpusConfig, SourceClip
from kinetext.motion.types import Motion
from kinetext.skeleton import JOINT_INDEX, KIT

FPS = 12.5
J = JOINT_INDEX

# A standing pose facing +z, +x = the character's left (mm).
REST = np.array(
    [
        [0, 950, 0], [0, 1050, 0], [0, 1250, 0], [0, 1400, 0], [0, 1550, 0],
        [180, 1400, 0], [200, 1150, 0], [210, 900, 0],
        [-180, 1400, 0], [-200, 1150, 0], [-210, 900, 0],
        [100, 950, 0], [100, 500, 0], [100, 80, 0], [100, 20, 120], [100, 20, 180],
        [-100, 950, 0], [-100, 500, 0], [-100, 80, 0], [-100, 20, 120], [-100, 20, 180],
    ],
    dtype=np.float64,
)  # fmt: skip


def make_clip(frames: int, step_left: float = 0.0, step_fwd: float = 0.0, yaw_deg: float = 0.0) -> np.ndarray:
    """A pose that moves each frame by (left, forward) mm in its own facing and turns by yaw_deg per frame, with a
    little leg swing so that the pose is not frozen."""
    out = np.empty((frames, 21, 3))
    pos = np.zeros(2)
    h = 0.0
    for t in range(frames):
        pose = REST.copy()
        swing = 150 * np.sin(t * 0.8)
        pose[[12, 13, 14, 15], 2] += swing
        pose[[17, 18, 19, 20], 2] -= swing
        pose = compose.rotate_about_y(pose[None], h, np.zeros(2))[0]
        pose[:, 0] += pos[0]
        pose[:, 2] += pos[1]
        out[t] = pose
        s, c = np.sin(h), np.cos(h)
        pos += np.array([c * step_left + s * step_fwd, -s * step_left + c * step_fwd])
        h += np.radians(yaw_deg)
    return out.astype(np.float32)


def wave(frames: int, hand: str) -> np.ndarray:
    """Standing, one wrist (or both) raised above the shoulder and swinging left-right."""
    p = make_clip(frames).astype(np.float64)
    sides = {"left": [(5, 6, 7)], "right": [(8, 9, 10)], "both": [(5, 6, 7), (8, 9, 10)]}[hand]
    for s, e, w in sides:
        p[:, e] = p[:, s] + [0, 200, 80]
        p[:, w] = p[:, e] + np.stack([120 * np.sin(np.arange(frames) * 1.3), np.full(frames, 200), np.zeros(frames)], 1)
    return p.astype(np.float32)


def test_headings_and_rotation_agree():
    p = make_clip(5)
    for deg in (-120, -30, 0, 45, 170):
        r = compose.rotate_about_y(p, np.radians(deg), np.zeros(2))
        assert np.degrees(headings(r)) == pytest.approx(deg, abs=1e-6)


def test_measure_direction_of_travel_and_turns():
    fwd = measure(make_clip(50, step_fwd=80), FPS)
    assert fwd.forward_mm == pytest.approx(49 * 80, rel=1e-3) and abs(fwd.left_mm) < 1
    assert rules.direction_of(fwd).travel == "forward"
    left = measure(make_clip(50, step_left=60), FPS)
    assert left.left_mm > 2900 and left.travel_heading_deg == pytest.approx(90, abs=0.5)
    assert rules.direction_of(left).travel == "left"
    back_right = measure(make_clip(50, step_left=-50, step_fwd=-50), FPS)
    assert rules.direction_of(back_right).travel == "backward-right"
    turn = measure(make_clip(50, step_fwd=80, yaw_deg=2.5), FPS)
    assert turn.heading_change_deg > 90 and rules.direction_of(turn).turn == "left"
    assert rules.direction_of(measure(make_clip(50, step_fwd=80, yaw_deg=-4), FPS)).turn_around


def test_measure_which_hand_moves():
    for hand in ("left", "right", "both"):
        m = measure(wave(60, hand), FPS)
        assert rules.moving_hand(m) == hand
        assert rules.direction_of(m).in_place
    m = measure(wave(60, "left"), FPS)
    assert m.left_hand_raise_mm > 0 > m.right_hand_raise_mm


def test_contradictions_name_the_measurement():
    assert rules.contradiction("walk", measure(make_clip(50, step_fwd=80), FPS), 1.0) is None
    static = rules.contradiction("walk", measure(make_clip(50), FPS), 1.0)
    assert static is not None and "barely travels" in static and "mm" in static
    assert "too short" in rules.contradiction("walk", measure(make_clip(8, step_fwd=80), FPS), 1.0)
    wrong = rules.contradiction("wave-left-hand", measure(wave(60, "right"), FPS), 1.0)
    assert wrong is not None and "right" in wrong
    turn = rules.contradiction("walk-turn-left", measure(make_clip(50, step_fwd=80, yaw_deg=-2.5), FPS), 1.0)
    assert turn is not None and "needs a left turn" in turn
    frozen = np.repeat(REST[None], 40, axis=0)
    assert "static" in rules.contradiction("bow", measure(frozen, FPS), 1.0)


def test_append_clip_is_continuous_and_rigid():
    a = make_clip(40, step_fwd=90)
    b = compose.rotate_about_y(make_clip(30, step_fwd=90, yaw_deg=2), np.radians(70), np.zeros(2))
    b[:, :, [0, 2]] += [5000.0, -3000.0]
    out, bounds = compose.sequential([a, b], FPS, transition_frames=5)
    assert out.shape == (69, 21, 3) and bounds == [(0, 39), (39, 69)]
    root = out[:, 0, [0, 2]].astype(np.float64)
    steps = np.linalg.norm(np.diff(root, axis=0), axis=1)
    assert steps.max() < 92  # no jump anywhere: every step is a walking step
    dh = np.abs(np.diff(np.degrees(headings(out))))
    assert dh.max() < 2.1 + 1e-3  # the second clip turns 2 deg a frame
    # after the transition, the second clip is only moved rigidly: its pairwise joint distances are unchanged
    d_in = np.linalg.norm(b[10, :, None] - b[10, None], axis=-1)
    d_out = np.linalg.norm(out[39 + 10, :, None] - out[39 + 10, None], axis=-1)
    assert np.allclose(d_in, d_out, atol=1e-2)
    # and its root path keeps its shape (distances travelled per frame)
    b_steps = np.linalg.norm(np.diff(b[6:, 0, [0, 2]], axis=0), axis=1)
    assert np.allclose(steps[39 + 6 :], b_steps, atol=1e-2)


def test_superimpose_takes_arms_from_upper_and_the_rest_from_lower():
    lower = make_clip(40, step_fwd=90, yaw_deg=1.5)
    upper = wave(30, "right")
    out = compose.superimpose(lower, upper)
    assert out.shape == (30, 21, 3)
    lo = compose.center_crop(lower, 30)
    non_arm = [j for j in range(21) if j not in compose.ARM_JOINTS]
    assert np.allclose(out[:, non_arm], lo[:, non_arm])
    arm_bones = [j - 1 for j in compose.ARM_JOINTS]  # bone_lengths index = joint - 1
    assert np.allclose(KIT.bone_lengths(out)[:, arm_bones], KIT.bone_lengths(upper)[:, arm_bones], atol=1e-2)
    m = measure(out, FPS)
    assert rules.moving_hand(m) == "right" and rules.direction_of(m).travel in ("forward", "forward-left")
    # the raised wrist stays above the neck of the walking body
    assert np.all(out[:, J["RW"], 1] > out[:, J["BLN"], 1])


def test_phrase_banks_cover_every_label_with_disjoint_test_phrasings():
    for content in rules.KNOWN_CONTENTS:
        bank = sentences.VERB_PHRASES[content]
        assert len(bank["train"]) >= 5 and len(bank["test"]) >= 2
        assert not {p for p, _ in bank["train"]} & {p for p, _ in bank["test"]}
    for style, words in sentences.STYLES.items():
        for kind in ("adj", "adv", "phrase"):
            assert words[kind]["train"] and words[kind]["test"], (style, kind)
    assert not set(sentences.FRAMES["train"]) & set(sentences.FRAMES["test"])


def test_sentences_are_plain_deterministic_and_split():
    d = rules.Direction("forward-left", "", False, False)
    motif = sentences.Motif("walk-left", "elderly", d, "both")
    a = sentences.single_sentences(motif, "train", 6, np.random.default_rng(3))
    b = sentences.single_sentences(motif, "train", 6, np.random.default_rng(3))
    t = sentences.single_sentences(motif, "test", 3, np.random.default_rng(3))
    assert a == b and len(set(a)) == 6 and len(t) == 3 and not set(a) & set(t)
    for s in a + t:
        assert sentences.ALLOWED.match(s) and "left" in s
    with pytest.raises(ValueError, match="characters"):
        sentences.check_sentence("a person walks forward.")
    with pytest.raises(ValueError, match="content label"):
        sentences.verb_phrases(sentences.Motif("juggle", "happy", d, ""), "train")


def _synthetic_clips() -> list[SourceClip]:
    clips = []
    styles = ["happy", "sad", "proud", "tired", "normal"]
    for i in range(30):
        style = styles[i % 5]
        kinds = [
            ("walk", make_clip(60 + i, step_fwd=70 + i)),
            ("walk-turn-left", make_clip(50 + i, step_fwd=70, yaw_deg=2.5)),
            ("wave-left-hand", wave(40 + i, "left")),
            ("raise-up-both-hands", wave(30 + i, "both")),
        ]
        for content, p in kinds:
            cid = f"synthetic_{content}_{style}_{i:03d}"
            labels = {"dataset": "0", "content": content, "style": style}
            clips.append(SourceClip(cid, f"{cid}.bvh", Motion(p, FPS, cid), labels))
    bad = make_clip(40)  # labelled walk but standing still
    clips.append(SourceClip("synthetic_walk_static", "x.bvh", Motion(bad, FPS), {"content": "walk", "style": "sad"}))
    return clips


SMALL = CorpusConfig(
    n_sequential=12,
    n_superimposed=8,
    n_novel_action_pairs=2,
    n_novel_style_pairs=2,
    n_test_novel_sequential=4,
    n_test_novel_superimposed=4,
)


def test_build_corpus_on_synthetic_clips():
    clips = _synthetic_clips()
    c = build_corpus(clips, seed=5, config=SMALL)
    assert [e.id for e in c.excluded] == ["synthetic_walk_static"]
    assert "barely travels" in c.excluded[0].reason and c.excluded[0].measurements["net_mm"] < 1000
    kinds = {(i.kind, i.split) for i in c}
    assert {("single", "train"), ("sequential", "train"), ("superimposed", "train"), ("single", "test_novel")} <= kinds
    again = build_corpus(list(reversed(clips)), seed=5, config=SMALL)
    assert [(i.id, i.sentences, i.split) for i in c] == [(i.id, i.sentences, i.split) for i in again]
    assert all(np.array_equal(x.positions, y.positions) for x, y in zip(c, again, strict=True))
    other = build_corpus(clips, seed=6, config=SMALL)
    assert [i.split for i in c] != [i.split for i in other]
    off = build_corpus(
        clips,
        seed=5,
        config=CorpusConfig(n_sequential=0, n_superimposed=0, n_test_novel_sequential=0, n_test_novel_superimposed=0),
    )
    assert {i.kind for i in off} == {"single"}


def test_build_corpus_rejects_bad_input():
    clips = _synthetic_clips()[:3]
    with pytest.raises(ValueError, match="duplicate"):
        build_corpus(clips + clips[:1], seed=0)
    slow = SourceClip("x", "x.bvh", Motion(make_clip(30, step_fwd=80), 30.0), {"content": "walk", "style": "sad"})
    with pytest.raises(ValueError, match="fps"):
        build_corpus(clips + [slow], seed=0)
    with pytest.raises(ValueError, match="labels lack"):
        SourceClip("y", "y.bvh", Motion(make_clip(3), FPS), {"content": "walk"})
