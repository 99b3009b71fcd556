"""kinetext's recipe for following the sentence (`--preset cpu-follow`): each option does what it names, and
all of them are off in the paper's presets."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from model_fixtures import ENCODER_INFO, synthetic_store, tiny_config, word_features

from kinetext.config import preset, set_option
from kinetext.data.batches import BatchSampler, PairDataset, canonical_sign
from kinetext.data.store import ClipRecord, DatasetStore
from kinetext.generation.generate import Generator
from kinetext.models.bundle import load_bundle
from kinetext.models.losses import masked_smooth_l1, trajectory_loss
from kinetext.motion.mirror import mirror_features
from kinetext.motion.representation import TRAJECTORY
from kinetext.text.words import mirror_sentence, rotate_sentence, word_counts
from kinetext.training.trainer import Trainer


def test_paper_presets_keep_the_paper_objective():
    for name in ("paper", "cpu"):
        c = preset(name)
        assert c.model.start_pose == "default" and c.loss.lambda_start == 0 and c.loss.lambda_traj == 0
        assert c.data.mirror == 0 and c.data.balance == 0
    c = preset("cpu-follow")
    assert c.model.start_pose == "sentence" and c.data.mirror > 0 and c.data.balance > 0 and c.loss.lambda_traj > 0
    assert (c.model.h1, c.model.h2, c.model.h) == (
        preset("cpu").model.h1,
        preset("cpu").model.h2,
        preset("cpu").model.h,
    )


def test_set_option_parses_by_type_and_names_bad_input():
    c = set_option(preset("cpu"), "data.mirror=0.5")
    assert c.data.mirror == 0.5 and preset("cpu").data.mirror == 0
    assert set_option(c, "model.start_pose=sentence").model.start_pose == "sentence"
    assert set_option(c, "model.two_stream=false").model.two_stream is False
    for bad, words in (("data.mirror", "SECTION.FIELD=VALUE"), ("data.nope=1", "no config field"),
                       ("data.mirror=x", "bad value"), ("data.mirror=2", "probability"),
                       ("model.start_pose=maybe", "start_pose")):  # fmt: skip
        with pytest.raises(ValueError, match=words):
            set_option(c, bad)


def test_mirror_sentence_swaps_sides_only():
    assert mirror_sentence("A person turns Left, then waves the right hand.") == (
        "A person turns Right, then waves the left hand."
    )
    assert mirror_sentence("walks clockwise leftwards") == "walks counterclockwise rightwards"
    assert mirror_sentence("a person walks forward") == "a person walks forward"
    assert mirror_sentence(mirror_sentence("turn left and right")) == "turn left and right"


def test_rotate_sentence_moves_one_modifier_only():
    assert rotate_sentence("a man walks, in a relaxed way") == "in a relaxed way, a man walks"
    assert rotate_sentence("in a relaxed way, a man walks") == "a man walks, in a relaxed way"
    assert rotate_sentence("normally, a man walks") == "a man walks, normally"
    assert rotate_sentence("slowly and stiffly, a man walks") == "a man walks, slowly and stiffly"
    assert rotate_sentence("A person walks forward, slowly.") == "Slowly, a person walks forward."
    assert rotate_sentence("Slowly, a person walks forward.") == "A person walks forward, slowly."
    assert rotate_sentence("NASA walks, slowly") == "Slowly, NASA walks"
    for same in ("a person walks forward, then waves", "someone walks, stops and walks on", "a person walks",
                 "a man walks, slowly, happily", "slowly, happily", "a man walks; slowly, he waves"):  # fmt: skip
        assert rotate_sentence(same) == same


def test_rotated_items_read_the_rotated_sentence_in_training_only(tmp_path):
    store = _labelled_store(tmp_path / "s")
    for rec in store.clips:
        rec.sentences = [rec.sentences[0] + ", in a relaxed way"]
    cfg = set_option(set_option(tiny_config(), "data.rotate=0.5"), "data.mirror=0.5").data
    words = word_features()
    ds = PairDataset(store, "train", words, cfg, seed=4, augment=True)
    plain = PairDataset(store, "train", words, cfg, seed=4)
    assert not any(plain.rotated(i, e) for i in range(len(plain)) for e in range(5)) and not plain.rotated_of
    flags = [(i, e) for i in range(len(ds)) for e in range(8) if ds.rotated(i, e)]
    assert 0.25 < len(flags) / (len(ds) * 8) < 0.75
    for i, e in flags[:6]:
        text = rotate_sentence(ds.sentences[ds.sentence(i, e)])
        assert text.startswith("in a relaxed way, ")
        if ds.mirrored(i, e):  # rotated first, then mirrored
            text = mirror_sentence(text)
        b = ds.batch([i], e)
        np.testing.assert_array_equal(b.words[0, : b.word_lengths[0]].numpy(), words([text])[0])
    with pytest.raises(ValueError, match="data.rotate"):
        set_option(preset("cpu"), "data.rotate=1.5")
    assert preset("cpu-follow").data.rotate == 0 and preset("paper").data.rotate == 0


def _labelled_store(path) -> DatasetStore:
    """Clips of two actions, 6 of "walk-turn-left" and 2 of "bow", with sided sentences."""
    rng = np.random.default_rng(0)
    records, positions, feats = [], [], []
    for i in range(8):
        content = "walk-turn-left" if i < 6 else "bow"
        sentence = "a person turns left" if i < 6 else "a person bows to the right"
        records.append(ClipRecord(f"c{i}", "x", [sentence], "train", labels={"content": content, "style": "normal"}))
        t = 20
        positions.append(np.zeros((t, 21, 3), np.float32))
        feats.append((100 + rng.normal(0, 10, (t, 64))).astype(np.float32))
    contacts = [np.zeros((len(p), 4), np.uint8) for p in positions]
    return DatasetStore.write(path, records, positions, 12.5, "synthetic", features=feats, contacts=contacts)


def test_mirrored_items_are_exact_mirror_images_with_swapped_sentences(tmp_path):
    store = _labelled_store(tmp_path / "s")
    cfg = set_option(tiny_config(), "data.mirror=0.5").data
    words = word_features()
    ds = PairDataset(store, "train", words, cfg, seed=3, augment=True)
    plain = PairDataset(store, "train", words, cfg, seed=3)  # augment=False: never mirrored (validation)
    assert not any(plain.mirrored(i, e) for i in range(len(plain)) for e in range(5))
    flags = [(i, e) for i in range(len(ds)) for e in range(6) if ds.mirrored(i, e)]
    assert 0.25 < len(flags) / (len(ds) * 6) < 0.75
    i, e = flags[0]
    b = ds.batch([i], e)
    raw = ds.motion(i, e) * ds.std + ds.mean
    want = (mirror_features(raw) - ds.mean) / ds.std
    np.testing.assert_allclose(b.features[0].numpy(), want, atol=1e-5)
    swapped = mirror_sentence(ds.sentences[ds.sentence(i, e)])
    np.testing.assert_array_equal(b.words[0, : b.word_lengths[0]].numpy(), words([swapped])[0])


def _turning_store(path) -> DatasetStore:
    """Clips turning right (turn rate -0.05 rad/frame over 20 frames: -54 deg), left, and not at all, some with a
    sentence that names a side."""
    rng = np.random.default_rng(1)
    rows = [(-0.05, "a person turns around"), (0.05, "a person turns around"), (-0.05, "a person turns right"),
            (0.0, "a person stands still"), (-0.05, "a person spins")]  # fmt: skip
    records, positions, feats = [], [], []
    for i, (rate, sentence) in enumerate(rows):
        records.append(ClipRecord(f"c{i}", "x", [sentence], "train", labels={"content": "turn", "style": "normal"}))
        f = (100 + rng.normal(0, 10, (20, 64))).astype(np.float32)
        f[:, TRAJECTORY] = [0.0, 5.0, rate]  # 5 mm/frame forward: 0.1 m, never sideways
        positions.append(np.zeros((20, 21, 3), np.float32))
        feats.append(f)
    contacts = [np.zeros((len(p), 4), np.uint8) for p in positions]
    return DatasetStore.write(path, records, positions, 12.5, "synthetic", features=feats, contacts=contacts)


def test_canonical_side_shows_unsided_turns_to_the_left(tmp_path):
    store = _turning_store(tmp_path / "s")
    words = word_features()
    for mirror in (0.0, 0.5):
        cfg = set_option(set_option(tiny_config(), f"data.mirror={mirror}"), "data.canonical_side=true").data
        ds = PairDataset(store, "train", words, cfg, seed=2, augment=True)
        for e in range(8):
            b = ds.batch(list(range(len(ds))), e)
            raw = b.features.numpy() * ds.std + ds.mean
            signs = [canonical_sign(r) for r in raw]
            assert signs[0] == signs[1] == signs[4] == 1  # unsided turns always go left, the right ones mirrored
            np.testing.assert_allclose(raw[0], mirror_features(ds.motion(0, e) * ds.std + ds.mean), atol=1e-3)
            np.testing.assert_array_equal(b.words[0, : b.word_lengths[0]].numpy(), words(["a person turns around"])[0])
            if mirror == 0.0:  # a sided sentence keeps its own motion, as does a motion that does not turn
                assert signs[2] == -1 and not np.allclose(raw[3], mirror_features(raw[3]), atol=1e-3)
                np.testing.assert_allclose(raw[3], ds.motion(3, e) * ds.std + ds.mean, atol=1e-3)
    off = PairDataset(store, "train", words, set_option(tiny_config(), "data.canonical_side=true").data, seed=2)
    assert not off.canonical  # validation (augment=False) is never changed
    assert canonical_sign(np.zeros((20, 64), np.float32)) == 0
    side = np.zeros((20, 64), np.float32)
    side[:, 61] = -40.0  # 0.76 m to the right, no forward travel
    assert canonical_sign(side) == -1 and canonical_sign(mirror_features(side)) == 1
    side[:, 62] = 60.0  # now mostly forward
    assert canonical_sign(side) == 0
    assert not preset("cpu-follow").data.canonical_side and not preset("paper").data.canonical_side


def test_balanced_sampling_draws_rare_actions_more_often(tmp_path):
    store = _labelled_store(tmp_path / "s")
    ds = PairDataset(store, "train", word_features(), set_option(tiny_config(), "data.balance=1.0").data)
    w = ds.weights()
    assert w.sum() == pytest.approx(len(ds))
    assert w[-1] / w[0] == pytest.approx(3.0)  # 6 takes against 2: n^-1
    sampler = BatchSampler(ds.lengths(), 2, seed=1, weights=w, drop_last=False)
    drawn = np.concatenate([np.concatenate(sampler.epoch_batches(e)) for e in range(200)])
    rare_share = np.isin(drawn, [6, 7]).mean()
    assert rare_share == pytest.approx(0.5, abs=0.05)  # balance 1: each action half the draws
    assert sampler.epoch_batches(4) == sampler.epoch_batches(4)  # deterministic per (seed, epoch)
    assert PairDataset(store, "train", word_features(), tiny_config().data).weights() is None


def test_trajectory_loss_counts_the_integrated_error():
    t = torch.zeros(1, 40, 64)
    mask = torch.ones(1, 40, dtype=torch.bool)
    assert float(trajectory_loss(t, t, mask, TRAJECTORY, 12.5)) == 0.0
    bias = t.clone()
    bias[..., TRAJECTORY.start + 2] = 0.1  # a small per-frame error in the turn rate
    per_frame = float(masked_smooth_l1(bias[..., TRAJECTORY], t[..., TRAJECTORY], mask))
    integrated = float(trajectory_loss(bias, t, mask, TRAJECTORY, 12.5))
    assert integrated > 3 * per_frame  # it grows with the heading error it adds up to
    padded = mask.clone()
    padded[:, 20:] = False
    junk = bias.clone()
    junk[:, 20:] = 50.0  # padding never counts
    assert float(trajectory_loss(junk, t, padded, TRAJECTORY, 12.5)) == pytest.approx(
        float(trajectory_loss(bias[:, :20], t[:, :20], mask[:, :20], TRAJECTORY, 12.5))
    )


@pytest.fixture(scope="module")
def start_run(tmp_path_factory):
    store = synthetic_store(tmp_path_factory.mktemp("store") / "s", n_train=12, n_val=4)
    cfg = tiny_config(epochs=3)
    for a in ("model.start_pose=sentence", "loss.lambda_start=1", "loss.lambda_traj=0.1", "data.mirror=0.5",
              "data.balance=0.5"):  # fmt: skip
        cfg = set_option(cfg, a)
    out = tmp_path_factory.mktemp("run")
    t = Trainer(cfg, store, out, word_features(), ENCODER_INFO, progress=False)
    t.fit()
    return t, out


def test_start_head_trains_and_its_loss_is_reported(start_run):
    t, out = start_run
    losses = t.model.training_losses(t.train_ds.batch(list(range(4)), 0))
    assert {"start", "traj"} <= set(losses)
    t.model.zero_grad()
    losses["total"].backward()
    head = [p.grad for p in t.model.start_head.parameters()]
    assert all(g is not None and float(g.abs().sum()) > 0 for g in head)
    header = (out / "metrics.csv").read_text().splitlines()[0]
    assert "start" in header and "traj" in header
    train = [x for ci in t.store.split("train") for x in t.store.clips[ci].sentences]
    for name in ("best.safetensors", "latest.safetensors"):  # the words generation reads as known
        vocab = load_bundle(out / name).vocabulary.counts
        assert vocab == word_counts(train) and vocab and all(c >= 2 for c in vocab.values())


def test_generation_starts_from_the_predicted_pose_only_for_first_segments(start_run):
    _, out = start_run
    ck = load_bundle(out / "best.safetensors")
    assert ck.model.has_start_head
    gen = Generator(ck, words=word_features())
    words = torch.from_numpy(word_features()(["a person waves"])[0])[None]
    with torch.no_grad():
        codes = ck.model.encode_text(words, torch.tensor([words.shape[1]]))
        p0 = ck.model.start_pose(codes)
        want = ck.model.decode(codes, p0, 6)[0].numpy()
        default = ck.model.decode(codes, ck.model.default_initial_pose[None], 6)[0].numpy()
    g = gen.generate("a person waves", frames=6)
    np.testing.assert_allclose((g.features - gen.mean) / gen.std, want, atol=1e-4)
    assert not np.allclose(want, default, atol=1e-3)
    # the second clause continues from the first clause's last pose, not from a predicted one
    two = gen.generate("a person waves, then a person waves", frames=12)
    first = (two.features[:6] - gen.mean) / gen.std
    np.testing.assert_allclose(first, want, atol=1e-4)
    with torch.no_grad():
        cont = ck.model.decode(codes, torch.from_numpy(first[-1:]), 6)[0].numpy()
    np.testing.assert_allclose((two.features[6:] - gen.mean) / gen.std, cont, atol=1e-4)
    # a given initial pose wins over the predicted one
    given = gen.generate_batch(["a person waves"], frames=6, initial_poses=(default[:1] * gen.std + gen.mean))[0]
    assert not np.allclose((given.features - gen.mean) / gen.std, want, atol=1e-3)


def test_word_dropout_leaves_words_out_in_training_only():
    words = np.arange(40, dtype=np.float32).reshape(10, 4)  # 10 words, K = 4
    ds = PairDataset.__new__(PairDataset)  # only the dropout rule is exercised: no store needed
    ds.seed, ds.word_dropout = 5, 0.3
    kept = [ds.dropped_words(i, e, words) for i in range(20) for e in range(10)]
    share = np.mean([len(k) for k in kept]) / len(words)
    assert 0.62 < share < 0.78  # ~70 % of the words stay
    for k in kept:  # the kept rows are the original words, in order, never none
        assert len(k) >= 1 and all(any(np.array_equal(r, w) for w in words) for r in k)
        assert np.all(np.diff(k[:, 0]) > 0)
    assert np.array_equal(ds.dropped_words(3, 2, words), ds.dropped_words(3, 2, words))  # from (seed, epoch, item)
    one = words[:1]
    assert ds.dropped_words(0, 0, one) is one
    ds.word_dropout = 0.0
    assert ds.dropped_words(0, 0, words) is words
    with pytest.raises(ValueError, match="word_dropout"):
        set_option(preset("cpu"), "data.word_dropout=1.0")
    assert preset("cpu-follow").data.word_dropout == 0 and preset("paper").data.word_dropout == 0


def test_bundled_preset_is_the_bundled_checkpoints_recipe():
    """`--preset bundled` is the config the bundled checkpoint was trained with (its header), field for field, but
    for the text width the trainer takes from the encoder and the preset's own name."""
    from dataclasses import asdict

    from kinetext.config import preset
    from kinetext.generation.generate import BUNDLED_CHECKPOINT
    from kinetext.models.bundle import read_header

    saved = read_header(BUNDLED_CHECKPOINT)["config"]
    ours = asdict(preset("bundled"))
    diffs = []
    for section, fields in ours.items():
        if not isinstance(fields, dict):
            continue
        for k, v in fields.items():
            got = saved[section][k]
            same = list(v) == list(got) if isinstance(v, list | tuple) else v == got
            if not same and (section, k) != ("model", "text_dim"):
                diffs.append(f"{section}.{k}: preset {v!r}, checkpoint {got!r}")
    assert not diffs, diffs
    assert ours["patience"] == saved["patience"] == 20
