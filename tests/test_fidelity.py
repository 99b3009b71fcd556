"""The action-fidelity benchmark separates right from wrong motions: captured clips pass their own label, their
mirror images and time reversals fail where the label has a side or a direction, a frozen pose fails, and the
pipeline (paths, segment bounds, rates, targets) scores a generator that returns ground truth at 100 %."""

from __future__ import annotations

import numpy as np
import pytest

from kinetext.data.corpus.bandai import load_source_clips
from kinetext.data.store import ClipRecord
from kinetext.evaluation import fidelity as F
from kinetext.generation.generate import Generation
from kinetext.motion.mirror import mirror_features, mirror_positions
from kinetext.motion.representation import from_features, initial_state, to_features

FPS = 12.5
LATERAL = {  # label -> what its mirror image is
    "walk-turn-left": "walk-turn-right",
    "walk-turn-right": "walk-turn-left",
    "raise-up-right-hand": "raise-up-left-hand",
    "raise-up-left-hand": "raise-up-right-hand",
    "wave-right-hand": "wave-left-hand",
    "wave-left-hand": "wave-right-hand",
}


@pytest.fixture(scope="module")
def clips(bandai_dir):
    want = set(LATERAL) | {"walk", "run", "walk-back", "bow", "raise-up-both-hands"}
    return [c for c in load_source_clips(bandai_dir, FPS, limit_per_label=3) if c.labels["content"] in want]


def _unit(content: str, stream: str = "") -> F.Unit:
    return F.Unit("x", "single", content, 0, stream)


def _passes(clip) -> bool:
    return F.judge(_unit(clip.labels["content"]), clip.motion.positions, FPS).passed


def test_ground_truth_passes_its_label(clips):
    contents = {c.labels["content"] for c in clips}
    assert len(contents) >= 10
    passed = [_passes(c) for c in clips]
    # 0.85: some captured styles fail the discriminating rules (elderly raises stay below the head, tired runs jog
    # at walking pace); tests/test_judge.py checks the rules against each other
    assert np.mean(passed) >= 0.85, [c.id for c, ok in zip(clips, passed, strict=True) if not ok]


def test_mirror_image_fails_a_sided_label_and_passes_the_other_side(clips):
    checked = 0
    for c in clips:
        label = c.labels["content"]
        if label not in LATERAL or not _passes(c):
            continue
        mirrored = mirror_positions(c.motion.positions)
        assert not F.judge(_unit(label), mirrored, FPS).passed, c.id
        assert F.judge(_unit(LATERAL[label]), mirrored, FPS).passed, c.id
        checked += 1
    assert checked >= 6


def test_time_reversal_fails_directed_locomotion(clips):
    checked = 0
    for c in clips:
        label = c.labels["content"]
        if label not in ("walk", "run", "walk-back", "walk-turn-left", "walk-turn-right") or not _passes(c):
            continue
        j = F.judge(_unit(label), c.motion.positions[::-1].copy(), FPS)
        assert not j.passed, c.id
        checked += 1
    assert checked >= 4


def test_frozen_pose_fails_everything(clips):
    for c in clips[:8]:
        frozen = np.repeat(c.motion.positions[:1], len(c.motion.positions), axis=0)
        j = F.judge(_unit(c.labels["content"]), frozen, FPS)
        assert not j.passed and "static" in j.reason


def test_upper_stream_waives_the_on_the_spot_rule(clips):
    walk = next(c for c in clips if c.labels["content"] == "walk" and _passes(c))
    # a walking clip is no hand action on the spot, and as the upper stream it is judged on the hands alone
    j = F.judge(_unit("wave-right-hand"), walk.motion.positions, FPS)
    assert not j.passed and "on the spot" in j.reason
    j = F.judge(_unit("wave-right-hand", "upper"), walk.motion.positions, FPS)
    assert "on the spot" not in j.reason


def test_mirror_features_match_mirrored_positions(clips):
    p = clips[0].motion.positions
    np.testing.assert_allclose(mirror_features(to_features(p)), to_features(mirror_positions(p)), atol=1e-3)
    f = to_features(p)
    np.testing.assert_array_equal(mirror_features(mirror_features(f)), f)


def test_wilson_interval():
    lo, hi = F.wilson(8, 10)
    assert 0.49 < lo < 0.5 and 0.94 < hi < 0.95  # the textbook values 0.490, 0.943
    assert F.wilson(0, 5)[0] == 0.0 and F.wilson(5, 5)[1] == 1.0


class _Store:
    """A duck-typed store: single clips and one sequential composition of real clips, all in `test`."""

    fps = FPS
    path = "memory"

    def __init__(self, clips):
        self.clips, self._pos = [], []
        for c in clips:
            p = c.motion.positions
            self.clips.append(
                ClipRecord(
                    c.id, "", ["s"], "test", frames=len(p), test_sentences=[f"held out {c.id}"], labels=dict(c.labels)
                )
            )
            self._pos.append(p)
        a, b = clips[0], next(c for c in clips if c.labels["content"] == "walk-turn-left")
        seq = np.concatenate(
            [a.motion.positions, b.motion.positions[1:] + (a.motion.positions[-1] - b.motion.positions[0])]
        )
        n = len(a.motion.positions)
        segs = [{"start": 0, "end": n, "sentence": "a"}, {"start": n, "end": len(seq), "sentence": "b"}]
        label = {"content": f"{a.labels['content']}>walk-turn-left", "style": "x"}
        self.clips.append(
            ClipRecord("seq", "", ["s"], "test", frames=len(seq), test_sentences=["held out seq"], labels=label,
                       kind="sequential", segments=segs)
        )  # fmt: skip
        self._pos.append(seq.astype(np.float32))

    def split(self, name):
        return list(range(len(self.clips))) if name == "test" else []

    def clip_positions(self, i):
        return self._pos[i]

    def clip_features(self, i):
        return to_features(self._pos[i])


class _Replay:
    """A generator that returns each item's ground truth (optionally mirrored), with its segment bounds."""

    def __init__(self, store, mirrored=False):
        self.by_sentence = {r.test_sentences[0]: i for i, r in enumerate(store.clips)}
        self.store, self.mirrored = store, mirrored

    def generate_batch(self, sentences, frames=None, split=True, batch_size=32, initial_poses=None, **_):
        out = []
        for s in sentences:
            i = self.by_sentence[s]
            p = self.store.clip_positions(i)
            f = to_features(p)
            if self.mirrored:
                f = mirror_features(f)
            pos = from_features(f, *initial_state(p))
            rec = self.store.clips[i]
            segs = [{"start": g["start"], "end": g["end"]} for g in rec.segments] or [{"start": 0, "end": len(p)}]
            out.append(Generation(s, pos, FPS, f, segs))
        return out


def test_pipeline_scores_ground_truth_fully_and_mirrors_lose_sided_actions(clips):
    good = [c for c in clips if _passes(c)]  # the raw clips include a few the corpus excluded
    store = _Store(good)
    results, meta = F.evaluate_fidelity({"replay": _Replay(store), "mirror": _Replay(store, True)}, store)
    assert meta["units"] == len(good) + 2  # the composition's two segments are judged separately
    by = {(r.name, r.path): r for r in results}
    for path in F.PATHS:
        r = by[("replay", path)]
        assert r.overall == pytest.approx(r.overall_gt)  # the same motions, the same verdicts
        assert all(j["passed"] == j["gt_passed"] for j in r.judgements)
        assert r.turn_error_deg < 1.0
        m = by[("mirror", path)]
        sided = [row for row in m.rows if row.action in LATERAL and row.gt_pass > 0]
        assert sided and all(row.model_pass < row.gt_pass for row in sided)
        assert m.confusion > 0.5  # mirrored turns turn the other way
    md = F.markdown(results, meta)
    assert "## Path `user`" in md and "MISSED" in md  # the mirrored model misses the sided targets
    unsided = {row.action: row.ratio for row in by[("mirror", "user")].rows}
    assert unsided["walk"] == pytest.approx(1.0)  # a mirrored straight walk is still a straight walk


def test_source_filter_scores_one_dataset_of_a_joined_store(clips):
    good = [c for c in clips if _passes(c)]
    store = _Store(good)
    for k, rec in enumerate(store.clips):  # pretend the store joins two datasets
        rec.source = "cmu" if k % 2 else "bandai"
    cmu = [r.id for r in store.clips if r.source == "cmu"]
    items = F.items_from_store(store, source="cmu")
    assert [it.clip_id for it in items] == cmu
    _, meta = F.evaluate_fidelity({"replay": _Replay(store)}, store, paths=("paper",), source="cmu")
    assert meta["source"] == "cmu" and meta["items"] == len(cmu)
    with pytest.raises(ValueError, match="source 'kit'"):
        F.evaluate_fidelity({"replay": _Replay(store)}, store, source="kit")


@pytest.mark.parametrize(
    ("content", "sentence", "judged"),
    [
        ("jump", "A person jumps approximately 50 centimeters forward.", "jump"),
        ("walk-turn-left", "Someone walks forward and then turns left.", "walk-turn-left"),
        ("walk-turn-right", "A person turns right and walks with his head lowered", "walk-turn-right"),
        ("walk-turn-right", "A person walks with an injured leg.", None),  # the turn is the motion's, not said
        ("walk-left", "A human is walking straight", None),
        ("walk", "A human is walking straight", "walk"),
        ("walk-turn-right", "A person turns left and walks on", None),  # the other side is not this label
        ("walk-turn-left", "A person is dancing.", None),  # names another action
        ("walk-turn-right", "A person stepping on and over obstacles.", None),  # names none we read
        ("turn", "A human performs a 270 degree counter clockwise jump.", None),
    ],
)
def test_human_sentence_is_judged_on_what_it_names(content, sentence, judged):
    assert F.human_sentence_content(content, sentence) == judged


def test_kitml_items_are_judged_on_their_sentence(clips):
    good = [c for c in clips if _passes(c)]
    store = _Store(good)
    turn = next(r for r in store.clips if r.labels.get("content") == "walk-turn-left")
    dance = next(r for r in store.clips if r is not turn and r.labels.get("content") == "walk-turn-left")
    for rec, text in ((turn, "A person walks and turns to the left."), (dance, "A person is dancing.")):
        rec.labels["kitml_ids"], rec.test_sentences = "00001", [text]
    units = {it.clip_id: [u.content for u in it.units] for it in F.items_from_store(store)}
    assert units[turn.id] == ["walk-turn-left"] and dance.id not in units
    others = [r for r in store.clips if r.kind == "single" and r not in (turn, dance)]
    assert all(units[r.id] == [r.labels["content"]] for r in others)  # a template's sentence: judged on its label


def test_fresh_phrasings_give_each_sentence_one_unit(clips):
    """experiments/fresh_fidelity.py: every sentence of a phrasings file is one item and one unit of its own
    (`fresh:ACTION:K`, so a paired comparison never merges two sentences); actions without a judged captured clip are
    left out; the ground-truth column is the captured clips' pass rate; the committed sets have 12 sentences for
    each of their actions."""
    import json
    from pathlib import Path

    from fresh_fidelity import captured_rates, fresh_items  # experiments/

    store = _Store([c for c in clips if _passes(c)])
    contents = {r.labels["content"] for r in store.clips if r.kind == "single"}
    phrasings = {"walk-turn-left": [f"someone turns left {k}" for k in range(5)], "no-such-action": ["a person x"]}
    items = fresh_items(store, phrasings, "test", None)
    assert [it.sentence for it in items] == phrasings["walk-turn-left"]
    assert [it.clip_id for it in items] == [f"fresh:walk-turn-left:{k}" for k in range(5)]
    assert all([u.content for u in it.units] == ["walk-turn-left"] for it in items)
    n, rate = captured_rates(store, "test", None)["walk-turn-left"]
    assert n == sum(r.labels["content"] == "walk-turn-left" for r in store.clips if r.kind == "single") and rate == 1.0
    gen = [F.Judgement(u, k % 2 == 0, "", 1.0, 90.0) for k, it in enumerate(items) for u in it.units]
    r = F.summarise("m", "user", None, gen, {}, {"walk-turn-left": (n, rate)})
    assert r.rows[0].gt_pass == 1.0 and r.rows[0].model_pass == pytest.approx(0.6)
    for name, actions in (("fresh-a.json", 21), ("fresh-b.json", 21), ("fresh-c.json", 22)):
        sets = json.loads((Path(__file__).parents[1] / "experiments" / "phrasings" / name).read_text())
        assert len(sets) == actions and all(len(v) == 12 and len(set(v)) == 12 for v in sets.values())
        assert "walk-turn-left" in sets and contents & set(sets)
