"""Blind text stays blind: no held-out verb phrase, and no word pair that only the held-out banks use, can reach a
training sentence through kinetext's extra phrasing bank, filled in every way the corpus fills it (Bandai's
directions, turns and hands; CMU's verbs as they are). The held-out banks test these words; a training sentence
holding them would make the held-out score a training score."""

from __future__ import annotations

import itertools
import re
from functools import cache

import pytest

from kinetext.data.corpus import cmu, extra_phrases, sentences
from kinetext.data.corpus.rules import Direction


def _words(text: str) -> str:
    return " " + " ".join(re.findall(r"[a-z]+", text.lower())) + " "


@cache
def _filled(part: str) -> list[str]:
    """Every verb phrase of `part` ("train", "test", "extra") as the corpus fills it, Bandai's and CMU's."""
    out = []
    dirs = [
        Direction(t, s, a, False) for t in sentences.TRAVEL_WORDS for s in ("", "left", "right") for a in (False, True)
    ]
    for content, hand in itertools.product(sentences.VERB_PHRASES, ("left", "right", "both", "")):
        for d in dirs:
            try:
                out += [
                    p
                    for pair in sentences.verb_phrases(sentences.Motif(content, "normal", d, hand), part)
                    for p in pair
                ]
            except (KeyError, ValueError):
                continue
    if part == "extra":
        out += [v for c in extra_phrases.EXTRA_CMU_VERBS for v in cmu.extra_cmu_bank(c)]
    else:
        out += [v for b in cmu.CMU_VERBS.values() for v in b[part]]
    return sorted(set(out))


@pytest.fixture(scope="module")
def held_out() -> list[str]:
    return _filled("test")


def test_no_held_out_verb_phrase_in_the_extra_bank(held_out):
    extra = [_words(p) for p in _filled("extra")]
    assert len(extra) > 500
    inside = sorted({h for h in held_out for e in extra if _words(h) in e})
    assert not inside, inside[:10]


def _pairs(texts: list[str]) -> set[str]:
    out = set()
    for t in texts:
        w = _words(t).split()
        out |= {f"{a} {b}" for a, b in zip(w, w[1:], strict=False)}
    return out


def test_no_held_out_only_word_pair_in_the_extra_bank(held_out):
    """Word pairs inside the held-out verb phrases (a placeholder breaks a pair) that no training verb phrase has
    ("springs up", "bounds into", "steps to") occur in no extra phrase the corpus uses, nor in any filled one where
    they join two content words. (Filled phrases do share function-word pairs such as "lifts a" with held-out ones.)"""
    only = extra_phrases.held_out_bigrams()
    assert {("springs", "up"), ("steps", "to")} <= only
    used = [p for pairs in extra_phrases.EXTRA_VERB_PHRASES.values() for pair in pairs for p in pair
            if all(extra_phrases.usable(q) for q in pair)]  # fmt: skip
    used += [v for c in extra_phrases.EXTRA_CMU_VERBS for v in cmu.extra_cmu_bank(c)]
    found = sorted({" ".join(b) for p in used for b in extra_phrases.bigrams(p) if b in only})
    assert not found, found[:10]
    words = extra_phrases.held_out_words()
    filled = _pairs(_filled("extra"))
    assert not {p for p in filled if set(p.split()) & words}


def test_the_bank_once_leaked_and_the_filter_drops_it():
    """Phrases of the bank that hold held-out text are in the file but never used: "springs up" (jump's held-out
    phrase), "steps to the side" (CMU sidestep's)."""
    raw = [p for pairs in extra_phrases.EXTRA_VERB_PHRASES.values() for pair in pairs for p in pair]
    raw += [v for vs in extra_phrases.EXTRA_CMU_VERBS.values() for v in vs]
    leaked = [p for p in raw if not extra_phrases.usable(p)]
    assert len(leaked) >= 20
    assert not extra_phrases.usable("steps to the side") and not extra_phrases.usable("springs up")
    assert extra_phrases.usable("walks {dir} at a leisurely pace")
