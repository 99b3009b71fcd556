"""`kinetext evaluate` end to end: a synthetic store, a toy checkpoint (GloVe words), a small evaluator."""

from __future__ import annotations

import csv
import dataclasses
import json

import numpy as np
import pytest
import torch
from eval_fixtures import ACTIONS, motion
from model_fixtures import tiny_glove_checkpoint

from kinetext import cli
from kinetext.data.store import ClipRecord, DatasetStore
from kinetext.evaluation import pipeline
from kinetext.generation.generate import Generator
from kinetext.generation.request import GenerationRequest
from kinetext.models.base import MotionTextModel
from kinetext.models.bundle import load_bundle
from kinetext.motion.representation import initial_state
from kinetext.text.cache import text_features


def _store(path):
    rng = np.random.default_rng(0)
    records, positions = [], []
    for i in range(48):
        split = ("train", "train", "test", "test_novel")[i % 4]
        a, b = ACTIONS[i % len(ACTIONS)], ACTIONS[(i // len(ACTIONS)) % len(ACTIONS)]
        if i % 3 == 0 and a != b:  # a sequential composition of two actions
            m1, m2 = motion(a, "slowly", 20, rng), motion(b, "quickly", 24, rng)
            m2 = m2 + (m1[-1:, :1] - m2[:1, :1]) * np.array([1, 0, 1])  # continue from where the first ended
            pos = np.concatenate([m1, m2])
            s1, s2 = f"a person {a} slowly", f"a person {b} quickly"
            rec = ClipRecord(
                f"seq{i}",
                "synthetic",
                [f"{s1} and then {b} quickly"],
                split,
                kind="sequential",
                segments=[{"start": 0, "end": 20, "sentence": s1}, {"start": 20, "end": 44, "sentence": s2}],
                test_sentences=[f"first {a}, then {b}"],
            )
        else:
            pos = motion(a, "slowly", int(rng.integers(24, 40)), rng)
            rec = ClipRecord(f"one{i}", "synthetic", [f"a person {a} slowly", f"someone {a}"], split)
            rec.test_sentences = [f"somebody {a}"]
        pos[..., 1] -= pos[..., 1].min()  # on the floor
        records.append(rec)
        positions.append(pos)
    return DatasetStore.write(path, records, positions, 12.5, "synthetic")


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    root = tmp_path_factory.mktemp("evalcmd")
    store = _store(root / "store")
    ckpt = tiny_glove_checkpoint(root / "toy.safetensors", store)
    cache = root / "cache"
    rc = cli.main(
        ["evaluate", "--train-evaluator", "--data", str(store.path), "--steps", "30", "--text-cache", str(cache)]
        + ["--no-progress"]
    )
    assert rc == 0
    yield store, ckpt, cache, root
    torch.set_num_threads(threads)


def test_evaluate_writes_every_table_and_figure(setup, capsys):
    store, ckpt, cache, root = setup
    out = root / "out"
    args = ["evaluate", str(ckpt), str(ckpt), "--data", str(store.path), "--out", str(out), "--text-cache", str(cache)]
    args += ["--names", "Toy", "Toy again", "--replications", "3", "--mm-texts", "4", "--mm-samples", "2"]
    assert cli.main([*args, "--no-progress"]) == 0
    printed = capsys.readouterr().out
    assert "Average Positional Error" in printed and "not with published tables" in printed
    for split in ("test", "test_novel"):
        for t in ("ape", "ave", "cee_see", "modern", "compositional", "plausibility"):
            assert (out / f"{split}_{t}.csv").is_file(), f"{split}_{t}.csv"
        assert (out / f"figure5_{split}.png").read_bytes()[:4] == b"\x89PNG"
    with open(out / "test_ape.csv") as fh:
        rows = list(csv.reader(fh))
    assert rows[0] == ["", "Toy", "Toy again"]
    # the same items and the same seed: two copies of a checkpoint get identical numbers
    assert all(r[1] == r[2] for r in rows[1:])
    results = json.loads((out / "results.json").read_text())
    test = results["splits"][0]
    assert test["split"] == "test" and test["items"] == 12 and test["segments"] > 0
    assert set(test["modern"]) == {"Ground truth", "Toy", "Toy again"}
    assert test["paper"]["Toy"]["cee"] != "n/a"  # the paper's model has codes
    plaus = test["plausibility"]
    assert list(plaus)[:2] == ["Ground truth", "Toy"] and "Toy (fitted: rigid body, planted feet)" in plaus
    assert plaus["Toy (fitted: rigid body, planted feet)"]["bone_var_max"] < 0.01
    report = (out / "report.md").read_text()
    assert "- command:" in report and "- machine:" in report and "split test_novel" in report


def test_ghosh2021_code_protocol_and_seeded_items(setup):
    store, ckpt, cache, root = setup
    out = root / "code"
    args = ["evaluate", str(ckpt), "--data", str(store.path), "--out", str(out), "--text-cache", str(cache)]
    args += ["--protocol", "ghosh2021-code", "--novel-split", "none", "--evaluator", str(root / "missing.x")]
    assert (
        cli.main([*args, "--no-progress"]) == 1
    )  # an evaluator that was asked for but is absent is an error, not a silent skip
    args = args[:-2]
    # the fixture's clips have 24-47 frames: none has a whole window of the official 64 frames
    assert cli.main([*args, "--no-progress", "--mm-samples", "0", "--replications", "2"]) == 1
    assert cli.main([*args, "--no-progress", "--mm-samples", "0", "--replications", "2", "--code-window", "16"]) == 0
    assert "z-normalised" in (out / "report.md").read_text()
    assert not (out / "test_novel_ape.csv").exists()
    a = pipeline.select_items(store, "test", "one", seed=3)
    b = pipeline.select_items(store, "test", "one", seed=3)
    assert [x.sentence for x in a] == [x.sentence for x in b]
    every = pipeline.select_items(store, "test", "all")
    assert len(every) > len(a)
    held = pipeline.select_items(store, "test", "held-out")
    assert all(x.sentence in store.record(x.clip).test_sentences for x in held)


def test_source_restricts_every_table_to_one_dataset(setup, capsys):
    """--source: the items of one dataset of a several-source store only (KIT-ML's human sentences: cmu), named
    in the report and the command line; a source with no clip in the split is one line."""
    store, ckpt, cache, root = setup
    records = [store.record(i) for i in store.split("test")]
    saved = [r.source for r in records]
    try:  # pretend the store joins two datasets
        for k, r in enumerate(records):
            r.source = "cmu" if k % 2 else "bandai"
        cmu = pipeline.select_items(store, "test", "all", source="cmu")
        assert {x.clip_id for x in cmu} == {r.id for r in records if r.source == "cmu"}
        assert len(cmu) < len(pipeline.select_items(store, "test", "all"))
    finally:
        for r, src in zip(records, saved, strict=True):
            r.source = src
    own = saved[0]
    out = root / "by-source"
    args = ["evaluate", str(ckpt), "--data", str(store.path), "--out", str(out), "--text-cache", str(cache)]
    args += ["--novel-split", "none", "--no-progress", "--mm-samples", "0", "--replications", "2"]
    assert cli.main([*args, "--source", own]) == 0
    report = (out / "report.md").read_text()
    assert f"source: {own} clips only" in report and f"--source {own}" in report
    assert cli.main([*args, "--source", "kit", "--out", str(root / "kit")]) == 1
    assert "split 'test' has 0 items of source 'kit'" in capsys.readouterr().err


def test_bad_arguments_are_clear(setup, capsys):
    store, ckpt, cache, _ = setup
    assert cli.main(["evaluate", "--data", str(store.path)]) == 1
    assert "at least one CHECKPOINT" in capsys.readouterr().err
    assert cli.main(["evaluate", str(ckpt), "--data", str(store.path), "--split", "nope"]) == 1
    assert "unknown split 'nope'" in capsys.readouterr().err


class _LengthDependent(MotionTextModel):
    """A generator whose every frame depends on the number of frames asked for (not causal)."""

    def generate_from_text(self, words, lengths, n_frames, initial_pose, frames=None):
        return torch.full((words.shape[0], n_frames, 64), n_frames / 100.0)


def test_batched_generation_matches_one_at_a_time(setup):
    store, ckpt_path, cache, _ = setup

    words, _ = text_features("glove", cache)
    ckpt = load_bundle(ckpt_path)
    gen = pipeline.evaluation_generator(ckpt, words)
    items = pipeline.select_items(store, "test", "one")
    lengths = [len(it.positions) for it in items]
    assert len(set(lengths)) > 1
    starts = [((0.0, 0.0), 0.0)] * len(items)
    init = np.stack([it.features[0] for it in items])
    sentences = [it.sentence for it in items]
    assert gen.causal(sentences[0])
    pos, _ = pipeline.generate_items(gen, sentences, lengths, init, starts)
    for k in (0, len(items) - 1):
        one, _ = pipeline.generate_items(gen, sentences[k : k + 1], lengths[k : k + 1], init[k : k + 1], starts)
        np.testing.assert_allclose(pos[k], one[0], atol=1e-2)
    fake = pipeline.evaluation_generator(dataclasses.replace(ckpt, model=_LengthDependent()), words)
    assert not fake.causal(sentences[0])
    _, feats = pipeline.generate_items(fake, sentences, lengths, init, starts)
    for f, n in zip(feats, lengths, strict=True):  # generated at its own length, not cropped
        stats = ckpt.normalisation
        np.testing.assert_allclose(f, np.broadcast_to(n / 100.0 * stats.std + stats.mean, (n, 64)), rtol=1e-6)


def test_pipeline_generates_what_the_generator_generates(setup):
    """Every evaluation road is `Generator.run`: the same requests give the same positions and features, bit for
    bit; the fitted rows are the Generator's own fit; the windows are requests chained on their last frames."""
    store, ckpt_path, cache, _ = setup
    words, _ = text_features("glove", cache)
    ckpt = load_bundle(ckpt_path)
    gen = pipeline.evaluation_generator(ckpt, words)
    items = pipeline.select_items(store, "test", "one")[:7]
    sentences = [it.sentence for it in items]
    lengths = [len(it.positions) for it in items]
    starts = [initial_state(it.positions) for it in items]
    init = np.stack([it.features[0] for it in items])
    for poses in (init, None):  # the ground truth's first pose; the model's own start
        pos, feats = pipeline.generate_items(gen, sentences, lengths, poses, starts, batch=3)
        want = gen.generate_batch(sentences[:1], frames=lengths[0], split=False, lexicon=False,
                                  initial_poses=None if poses is None else poses[:1], starts=starts[:1])  # fmt: skip
        np.testing.assert_allclose(feats[0], want[0].features, rtol=1e-5, atol=1e-4)  # alone: another batch shape
        requests = [
            GenerationRequest(s, n, None if poses is None else poses[i], starts[i], split=False, lexicon=False)
            for i, (s, n) in enumerate(zip(sentences, lengths, strict=True))
        ]
        for g, p, f in zip(gen.run(requests, batch_size=3), pos, feats, strict=True):
            np.testing.assert_array_equal(g.positions, p)
            np.testing.assert_array_equal(g.features, f)
    fitted = Generator(ckpt, words=words, lexicon=False)  # the user's default: the body fit on
    fit_rows = fitted.run(requests, batch_size=3)
    for g, p in zip(fit_rows, pos, strict=True):
        np.testing.assert_array_equal(g.positions, gen.fit_body(p))
    window, n_win = 8, [2, 0, 3, 1, 1, 2, 0]
    out = pipeline.generate_windows(gen, sentences, n_win, init, window=window, batch=2)
    for i, n in enumerate(n_win):
        pose, chain = init[i], []
        for _ in range(n):
            f = gen.generate_batch([sentences[i]], frames=window, split=False, lexicon=False, initial_poses=pose[None])
            chain.append(f[0].features)
            pose = f[0].features[-1]
        assert out[i].shape == (n * window, 64)
        np.testing.assert_allclose(out[i], np.concatenate(chain) if chain else out[i], rtol=1e-5, atol=1e-4)
