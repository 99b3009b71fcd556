"""Sentences from anyone: empty, blank, punctuation only, 10,000 characters, other languages, emoji, control
characters. One rule (`kinetext.text.words.validate_sentence`) shared by the encoders (through `split_words`),
generation and the dataset readers: a clear one-line SentenceError (a ValueError) or the documented cleaning."""

from __future__ import annotations

import time
import unicodedata

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from model_fixtures import ENCODER_INFO, bundle_of, tiny_config, word_features

from kinetext.generation.generate import Generator
from kinetext.models.bundle import save_bundle
from kinetext.models.registry import build_model
from kinetext.text.words import (
    MAX_SENTENCE_CHARS,
    EmptySentenceError,
    SentenceError,
    split_words,
    validate_sentence,
)

REFUSED = {
    "": (EmptySentenceError, "empty sentence"),
    "   \t\n ": (EmptySentenceError, "empty sentence"),
    "... !?": (EmptySentenceError, "empty sentence"),
    "\u200b\ufeff\x00": (EmptySentenceError, "empty sentence"),
    "a" * 10_000: (SentenceError, "sentence is 10000 characters long, at most 1000 are allowed"),
    "walk " * 201: (SentenceError, "sentence is 1004 characters long"),
    "🙂🙂 👍": (SentenceError, "no letters"),
    "42 7": (SentenceError, "no letters"),
    "a person \ud800 walks": (SentenceError, r"lone surrogate U\+D800 at 9"),
    None: (SentenceError, "sentence must be a str, got NoneType"),
    b"a person walks": (SentenceError, "sentence must be a str, got bytes"),
}


@pytest.mark.parametrize("sentence", list(REFUSED), ids=lambda s: repr(s)[:20])
def test_refused_with_one_clear_line(sentence):
    kind, match = REFUSED[sentence]
    for fn in (validate_sentence, split_words):
        with pytest.raises(kind, match=match) as e:
            fn(sentence)
        assert isinstance(e.value, ValueError)
        assert "\n" not in str(e.value) and len(str(e.value)) < 200


ACCEPTED = {
    "A person walks forward.": "A person walks forward.",
    "  a\tperson\nwalks  ": "a person walks",
    "a per\u200bson\x00 walks\x1b": "a person walks",  # invisible and control characters are dropped
    "cafe\u0301 walk": "caf\u00e9 walk",  # NFC
    "Une personne marche en rond": "Une personne marche en rond",
    "человек идёт вперёд": "человек идёт вперёд",
    "一个人在走路": "一个人在走路",
    "a person waves 👋 happily": "a person waves 👋 happily",
    "x" + "y" * (MAX_SENTENCE_CHARS - 1): "x" + "y" * (MAX_SENTENCE_CHARS - 1),
}


@pytest.mark.parametrize("sentence", list(ACCEPTED), ids=lambda s: repr(s)[:20])
def test_documented_handling(sentence):
    assert validate_sentence(sentence) == ACCEPTED[sentence]
    assert split_words(sentence) == split_words(ACCEPTED[sentence])


def test_words():
    assert split_words("A person walks, then stops!") == ["A", "person", "walks", "then", "stops"]
    assert split_words("一个人在走路") == ["一个人在走路"]  # no spaces: one word (the tokenizer splits it further)
    assert split_words("waves 👋 -- happily") == ["waves", "👋", "happily"]


def test_huge_input_refused_fast():
    t0 = time.perf_counter()
    with pytest.raises(SentenceError, match="sentence is 50000000 characters long"):
        validate_sentence("a" * 50_000_000)
    assert time.perf_counter() - t0 < 1.0


TRIED = {"n": 0}


@settings(max_examples=300, deadline=None, database=None)
@given(st.text(max_size=80) | st.text(alphabet=st.characters(codec="utf-8"), max_size=1100))
def test_property_clean_or_one_error(s):
    TRIED["n"] += 1
    try:
        out = validate_sentence(s)
    except SentenceError as e:
        assert "\n" not in str(e) and len(str(e)) < 200
        return
    assert out == validate_sentence(out)  # idempotent
    assert out == out.strip() and "  " not in out and len(out) <= MAX_SENTENCE_CHARS
    assert any(c.isalpha() for c in out)
    assert not any(unicodedata.category(c) in ("Cc", "Cf", "Cs") for c in out)
    assert split_words(s) == split_words(out) and split_words(out)


# ---- generation and encoders use the same rule --------------------------------------------------------------


@pytest.fixture(scope="module")
def gen(tmp_path_factory):
    torch.set_num_threads(1)
    cfg = tiny_config()
    cfg.model.text_dim = 24
    torch.manual_seed(0)
    model = build_model(cfg)
    path = tmp_path_factory.mktemp("ck") / "m.safetensors"
    save_bundle(path, bundle_of(model, cfg, np.zeros(64), np.ones(64), ENCODER_INFO, "medoid_first_frame", None, 12.5))
    return Generator.load(path, words=word_features(24))


@pytest.mark.parametrize("sentence", ["?!", "a" * 10_000, "🙂", "walks \ud800", "\u200b"], ids=repr)
def test_generation_refuses_like_the_encoder(gen, sentence):
    with pytest.raises(SentenceError) as refused:
        validate_sentence(sentence)
    with pytest.raises(SentenceError) as e:
        gen.generate_batch(["a person walks", sentence], frames=4)
    assert str(e.value) == str(refused.value)


@pytest.mark.parametrize("sentence", ["", "  "])
def test_generation_refuses_blank(gen, sentence):
    # generate.py checks blank sentences itself first (plain ValueError, same wording)
    with pytest.raises(ValueError, match="empty sentence"):
        gen.generate_batch([sentence], frames=4)


def test_generation_cleans_the_sentence(gen):
    g = gen.generate_batch(["  a per\u200bson\twalks\x00 ", "Une personne marche 👋"], frames=4)
    assert [x.sentence for x in g] == ["a person walks", "Une personne marche 👋"]
    assert all(x.frames == 4 and np.isfinite(x.positions).all() for x in g)


def test_minilm_non_english_and_emoji():
    from kinetext.text.encoders import make_encoder

    enc = make_encoder("minilm")
    sentences = ["a person 🙂 walks", "Une personne marche", "человек идёт", "一个人在走路", "a\u200b person"]
    feats = enc.encode(sentences)
    assert [f.shape[0] for f in feats] == [len(split_words(s)) for s in sentences] == [4, 3, 2, 1, 2]
    assert all(np.isfinite(f).all() for f in feats)
    # the emoji is an unknown piece, the invisible character is gone
    assert enc._tokenizer.tokenize(" ".join(split_words(sentences[0])))[2] == "[UNK]"
    np.testing.assert_allclose(feats[4], enc.encode(["a person"])[0], atol=1e-5)
