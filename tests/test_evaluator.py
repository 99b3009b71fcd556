"""The contrastive text–motion evaluator and the metrics on its embeddings."""

from __future__ import annotations

import zlib

import numpy as np
import pytest
import torch
from eval_fixtures import dataset as _dataset

from kinetext.evaluation import evaluator as ev
from kinetext.motion.representation import to_features


def _word_features(dim: int = 16):
    vocab: dict[str, np.ndarray] = {}

    def featurise(sentences: list[str]) -> list[np.ndarray]:
        out = []
        for s in sentences:
            vecs = []
            for w in s.split():
                if w not in vocab:
                    vocab[w] = np.random.default_rng(zlib.crc32(w.encode())).normal(size=dim).astype(np.float32)
                vecs.append(vocab[w])
            out.append(np.stack(vecs))
        return out

    return featurise


@pytest.fixture(scope="module")
def trained() -> tuple[ev.TextMotionEvaluator, object]:
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # the machine's cores are shared: one thread is several times faster here
    sentences, motions = _dataset(240, seed=0)
    pairs = [
        ev.TrainingPair(s, to_features(m), str(i)) for i, (s, m) in enumerate(zip(sentences, motions, strict=True))
    ]
    feats = _word_features()
    cfg = ev.EvaluatorConfig(hidden=32, embed_dim=32, steps=250, batch_size=32, lr=3e-3, seed=0)
    try:
        model = ev.train_evaluator(pairs, feats, 16, "test-words", cfg)
    finally:
        torch.set_num_threads(threads)
    return model, feats


def test_r_precision_on_ground_truth_is_well_above_chance(trained):
    model, feats = trained
    sentences, motions = _dataset(96, seed=1)  # unseen motions
    text = model.embed_text(feats(sentences))
    motion = model.embed_positions(motions)
    assert text.shape == motion.shape == (96, 32)
    np.testing.assert_allclose(np.linalg.norm(motion, axis=1), 1.0, rtol=1e-5)
    res = ev.modern_metrics(text, motion, motion, replications=5, seed=0)
    chance = 1 / ev.R_PRECISION_BATCH
    assert res["R-precision top-1"].mean > 5 * chance
    assert res["R-precision top-3"].mean > 0.5
    assert res["R-precision top-1"].mean <= res["R-precision top-2"].mean <= res["R-precision top-3"].mean
    # a wrong pairing (sentences shuffled) drops towards chance, and the matched distance grows
    perm = np.random.default_rng(3).permutation(96)
    bad = ev.modern_metrics(text[perm], motion, motion, replications=5, seed=0)
    assert bad["R-precision top-3"].mean < res["R-precision top-3"].mean - 0.2
    assert bad["MM-Dist"].mean > res["MM-Dist"].mean


def test_fid_tells_motions_apart(trained):
    model, _ = trained
    _, motions = _dataset(96, seed=2)
    gt = model.embed_positions(motions)
    frozen = model.embed_positions([np.repeat(m[:1], len(m), axis=0) for m in motions])  # a static pose each
    same = ev.modern_metrics(np.zeros_like(gt), gt, gt, replications=5)["FID"].mean
    static = ev.modern_metrics(np.zeros_like(gt), gt, frozen, replications=5)["FID"].mean
    assert static > 5 * max(same, 1e-3)


def test_checkpoint_round_trip(tmp_path, trained):
    model, feats = trained
    path = model.save(tmp_path / "evaluator.safetensors")
    again = ev.TextMotionEvaluator.load(path)
    _, motions = _dataset(4, seed=5)
    np.testing.assert_allclose(again.embed_positions(motions), model.embed_positions(motions), atol=1e-6)
    words = feats(["a person waves quickly"])
    np.testing.assert_allclose(again.embed_text(words), model.embed_text(words), atol=1e-6)
    assert again.text_identity == "test-words" and again.meta["steps"] == 250
    (tmp_path / "bad.safetensors").write_bytes(b"not a checkpoint")
    with pytest.raises(ValueError, match="bad.safetensors"):
        ev.TextMotionEvaluator.load(tmp_path / "bad.safetensors")


def test_metric_functions_known_values():
    rng = np.random.default_rng(0)
    a = rng.normal(size=(500, 4))
    assert ev.fid(a, a) == pytest.approx(0.0, abs=1e-6)
    assert ev.fid(a, a + 2.0) == pytest.approx(16.0, rel=1e-6)  # a mean shift of 2 on 4 axes
    # perfectly separated pairs: every sentence finds its motion first
    emb = np.eye(40)
    hits, mm = ev.r_precision(emb, emb, np.arange(40))
    np.testing.assert_array_equal(hits, [1, 1, 1])
    assert mm == 0.0
    # diversity of unit vectors e_i, e_j: sqrt(2) unless the same pair is drawn
    assert 1.0 < ev.diversity(emb, rng) <= np.sqrt(2)
    groups = np.stack([np.zeros((10, 3)), np.ones((10, 3))])  # identical generations -> 0
    assert ev.multimodality(groups, rng) == 0.0
    est = ev.estimate([1.0, 2.0, 3.0])
    assert est.mean == 2.0 and est.ci == pytest.approx(1.96 * np.std([1, 2, 3]) / np.sqrt(3))


def test_compositional_scores():
    # two-clause compositions whose segments match their own clause exactly
    clauses = np.eye(8)
    seg_text = clauses[[0, 1, 2, 3, 4, 5, 6, 7]]
    groups = np.array([0, 0, 1, 1, 2, 2, 3, 3])
    good = ev.compositional_scores(seg_text, seg_text.copy(), groups, replications=3)
    assert good["Segment own-clause acc."].mean == 1.0 and good["Segment R@1"].mean == 1.0
    swapped = seg_text[[1, 0, 3, 2, 5, 4, 7, 6]]  # each segment shows the other clause
    bad = ev.compositional_scores(seg_text, swapped, groups, replications=3)
    assert bad["Segment own-clause acc."].mean == 0.0
