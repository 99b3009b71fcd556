"""Sentence snapping (kinetext.generation.snap): the nearest training sentence by sided sentence vector, mirror
images searched without being stored, the bank file's round trip and refusals, and both generators reading each
clause as its nearest training sentence only on the user's road."""

from __future__ import annotations

import numpy as np
import pytest
from masked_fixtures import HashEncoder

from kinetext import cli
from kinetext.generation import snap
from kinetext.generation.generate import Generator
from kinetext.models.fileformat import CheckpointError
from kinetext.models.masked import SidedSentenceEncoder

BANK_TEXTS = ["a person walks forward", "a person waves the right hand", "a person jumps up and down"]


def _bank(encoder, vocabulary_sha256: str = "0" * 64) -> snap.SentenceBank:
    return snap.SentenceBank(BANK_TEXTS, encoder.encode(BANK_TEXTS), encoder.identity, vocabulary_sha256,
                             encoder.side_scale)  # fmt: skip


def test_mirror_images_are_searched_without_being_stored():
    enc = SidedSentenceEncoder(HashEncoder())
    bank = _bank(enc)
    np.testing.assert_allclose(snap.mirrored(bank.vectors, enc.side_scale)[1],
                               enc.encode(["a person waves the left hand"])[0], atol=1e-6)  # fmt: skip
    found = bank.nearest(enc.encode(["a person waves the left hand", "a person walks forward"]))
    assert found[0][0] == "a person waves the left hand" and found[0][1] == pytest.approx(1.0, abs=1e-5)
    assert found[1][0] == "a person walks forward"  # a sentence of the bank is its own nearest


def test_bank_file_round_trip_and_one_line_refusals(tmp_path):
    enc = SidedSentenceEncoder(HashEncoder())
    bank = _bank(enc)
    path = snap.save_bank(tmp_path / "b.safetensors", bank, {"path": "store"})
    back = snap.load_bank(path)
    assert back.texts == BANK_TEXTS and back.encoder == enc.identity and back.side_scale == enc.side_scale
    assert np.abs(back.vectors - bank.vectors).max() <= np.abs(bank.vectors).max() / 254 + 1e-7  # int8 per row
    queries = enc.encode(["a person waves the left hand", *BANK_TEXTS])
    assert [t for t, _ in back.nearest(queries)] == [t for t, _ in bank.nearest(queries)]
    raw = bytearray(path.read_bytes())
    raw[-5] ^= 0xFF  # a flipped byte in the vectors
    (tmp_path / "bad.safetensors").write_bytes(bytes(raw))
    with pytest.raises(CheckpointError, match="bad.safetensors: the vectors do not match"):
        snap.load_bank(tmp_path / "bad.safetensors")
    (tmp_path / "junk.safetensors").write_bytes(b"junk")
    with pytest.raises(CheckpointError, match="junk.safetensors: not a readable safetensors"):
        snap.load_bank(tmp_path / "junk.safetensors")


def test_a_model_finds_the_bank_of_its_own_training_store(tmp_path, monkeypatch):
    enc = SidedSentenceEncoder(HashEncoder())
    vocab = {"a": 3, "person": 3, "walks": 1}
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    monkeypatch.delenv(snap.BANK_ENV, raising=False)
    snapper, why = snap.find_snapper(vocab, enc)
    assert snapper is None and "kinetext sentence-bank --data STORE" in why
    snap.save_bank(snap.bank_path(vocab), _bank(enc, snap.vocabulary_digest(vocab)))
    snapper, where = snap.find_snapper(vocab, enc)
    assert snapper is not None and where == str(snap.bank_path(vocab))
    assert snapper.snap(["a person waves the left hand"]) == {
        "a person waves the left hand": "a person waves the left hand"
    }
    one = snap.SentenceBank(["A person hops."], enc.encode(["A person hops."]), enc.identity, "0" * 64, enc.side_scale)
    assert snap.Snapper(one, enc).snap(["a person hops", "a person runs"]) == {
        "a person hops": "a person hops",  # only case and punctuation differ: kept as typed
        "a person runs": "A person hops.",
    }
    other = {**vocab, "runs": 1}  # a model trained on another store: another path, and this bank is not its
    assert snap.bank_path(other) != snap.bank_path(vocab)
    monkeypatch.setenv(snap.BANK_ENV, str(snap.bank_path(vocab)))
    snapper, why = snap.find_snapper(other, enc)
    assert snapper is None and "another store's training sentences" in why


@pytest.fixture(scope="module")
def bundled_bank(tmp_path_factory):
    """A bank of three sentences keyed to the bundled model's vocabulary, encoded by the real sided MiniLM."""
    gen = Generator.load()
    enc = SidedSentenceEncoder()
    path = tmp_path_factory.mktemp("bank") / "bank.safetensors"
    snap.save_bank(path, _bank(enc, snap.vocabulary_digest(gen.ckpt.vocabulary.counts)))
    return path


def test_the_paper_generator_reads_each_clause_as_its_nearest_training_sentence(bundled_bank, monkeypatch):
    monkeypatch.setenv(snap.BANK_ENV, str(bundled_bank))
    gen = Generator.load()
    g = gen.generate("someone strides ahead, then hops in place", frames=40)
    targets = [b for _, b in g.rewrites]
    assert targets[-2:] == ["a person walks forward", "a person jumps up and down"]
    assert [s["lower"] for s in g.segments] == ["a person walks forward", "a person jumps up and down"]
    as_bank = gen.generate("a person walks forward, then a person jumps up and down", frames=40, lexicon=False)
    np.testing.assert_array_equal(g.positions, as_bank.positions)  # exactly the bank's sentences' motion
    literal = gen.generate("someone strides ahead, then hops in place", frames=40, lexicon=False)
    assert literal.rewrites == [] and literal.segments[0]["lower"] != "a person walks forward"
    off = Generator.load(snap=False).generate("someone strides ahead", frames=20)
    assert "a person walks forward" not in [b for _, b in off.rewrites] and not off.segments[0]["lower"].startswith(
        "a person walks forward"
    )


def test_generate_says_when_there_is_no_bank_and_no_snap_turns_it_off(bundled_bank, tmp_path, monkeypatch, capsys):
    monkeypatch.setenv(snap.BANK_ENV, str(tmp_path / "none.safetensors"))
    assert cli.main(["generate", "a person walks forward", "--frames", "20", "-o", str(tmp_path / "a.npy")]) == 0
    assert "note: clauses are read as written: no sentence bank at" in capsys.readouterr().err
    monkeypatch.setenv(snap.BANK_ENV, str(bundled_bank))
    assert cli.main(["generate", "someone strides ahead", "--frames", "20", "-o", str(tmp_path / "b.npy")]) == 0
    out = capsys.readouterr()
    assert "'a person walks forward'" in out.out and "note:" not in out.err
    assert cli.main(["generate", "someone strides ahead", "--frames", "20", "--no-snap", "-o",
                     str(tmp_path / "c.npy")]) == 0  # fmt: skip
    assert "'a person walks forward'" not in capsys.readouterr().out


def test_a_bank_is_built_for_a_model_whose_store_it_is(tmp_path, capsys):
    """The bank is keyed by the model's vocabulary; a store whose training words are not the model's is refused, by
    `build_bank` and by `kinetext sentence-bank` (one line, before anything is encoded or written)."""
    from masked_fixtures import synthetic_store

    from kinetext.data.store import training_vocabulary

    store = synthetic_store(tmp_path / "store")
    enc = SidedSentenceEncoder(HashEncoder())
    own = training_vocabulary(store)
    close = {**own, "ambles": 1}  # the model's words: the store's and one more (a phrasing worded anew)
    bank = snap.build_bank(store, enc, vocabulary=close)
    assert bank.vocabulary_sha256 == snap.vocabulary_digest(close) and set(bank.texts) <= {
        s for c in store.clips for s in c.sentences
    }
    with pytest.raises(ValueError, match=r"share 0% of their words with the model's \(at least 90% needed\)"):
        snap.build_bank(store, enc, vocabulary={"pirouettes": 3, "gracefully": 2})
    out = tmp_path / "bank.safetensors"
    assert cli.main(["sentence-bank", "--data", str(store.path), "--out", str(out)]) == 1  # the bundled model's
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "not the store it was trained on" in err and not out.exists()
