"""kinetext's extra training bank of verb phrases (not the paper's; used only with `CorpusConfig.extra_phrasings`).

The template banks of `phrases.VERB_PHRASES` and `phrases.CMU_VERBS` give each action five or six training verb
phrases, so a model trained on them reads little of how people phrase an action. This bank (tables/extra_phrases.json)
adds about fifteen more per action, written for kinetext (2026-12-18) by a separate writing session: the same
placeholders ({dir}, {turn}, {hand}, {arm}, {with}) and form ((present, gerund) pairs; present-tense phrases for CMU's
actions). That session was meant to see only the training banks, yet 24 of the 73 held-out verb phrases turned up in
its bank verbatim, so the bank is not trusted to be disjoint: `usable` drops every phrase that holds a word of the
held-out banks that no training bank uses (`held_out_words`: "veers", "ambles", "springs", ...), a word pair only the
held-out banks use (`held_out_bigrams`: "steps to", ...) or a held-out verb phrase itself
(tests/test_disjoint_text.py). `sentences.extra_bank` and `cmu.extra_cmu_bank` apply the filter.
"""

from __future__ import annotations

import re
from functools import cache

from kinetext.data.corpus import phrases, tables
from kinetext.data.corpus.tables import TEXT, list_of, mapping, pair_of

VP = tuple[str, str]

_TABLES = tables.load(
    "extra_phrases", {"EXTRA_VERB_PHRASES": mapping(list_of(pair_of(TEXT))), "EXTRA_CMU_VERBS": mapping(list_of(TEXT))}
)
# Bandai content -> (present, gerund) pairs, placeholders as in `phrases.VERB_PHRASES`
EXTRA_VERB_PHRASES: dict[str, list[VP]] = _TABLES["EXTRA_VERB_PHRASES"]
# CMU content -> present-tense verb phrases, as `phrases.CMU_VERBS`
EXTRA_CMU_VERBS: dict[str, list[str]] = _TABLES["EXTRA_CMU_VERBS"]


def _words(text: str) -> list[str]:
    """A phrase's words, a placeholder ({dir}, {hand}, ...) breaking the run (no bigram spans it)."""
    return re.sub(r"\{\w+\}", " | ", text.lower()).split()


def bigrams(text: str) -> set[tuple[str, str]]:
    w = _words(text)
    return {(a, b) for a, b in zip(w, w[1:], strict=False) if "|" not in (a, b)}


def _bank_phrases(part: str) -> list[str]:
    texts = [p for v in phrases.VERB_PHRASES.values() for pair in v[part] for p in pair]
    return texts + [v for b in phrases.CMU_VERBS.values() for v in b[part]]


@cache
def held_out_words() -> frozenset[str]:
    """The words the held-out phrasings test: in a held-out bank (Bandai's or CMU's), in no training bank."""
    test = phrases.bandai_words("test") | phrases.cmu_words("test")
    return test - phrases.bandai_words("train") - phrases.cmu_words("train")


@cache
def held_out_phrases() -> tuple[str, ...]:
    """The held-out verb phrases (Bandai's and CMU's), as word strings with each placeholder as "|"."""
    return tuple(sorted({" ".join(_words(t)) for t in _bank_phrases("test")}))


@cache
def held_out_bigrams() -> frozenset[tuple[str, str]]:
    """Word pairs of the held-out verb phrases that no training verb phrase has ("springs up", "steps to")."""
    train = set().union(*(bigrams(t) for t in _bank_phrases("train")))
    return frozenset(set().union(*(bigrams(t) for t in _bank_phrases("test"))) - train)


def usable(text: str) -> bool:
    """Whether a phrase may train: plain lower-case words (no hyphen or apostrophe: the corpus's sentences are
    words and commas, `sentences.ALLOWED`), no held-out word, no held-out-only word pair, and no held-out verb phrase
    inside it (placeholders are no words); so no held-out sentence can be written from the extra bank."""
    plain = re.sub(r"\{\w+\}", " ", text)
    if not re.fullmatch(r"[a-z ]+", plain) or set(plain.split()) & held_out_words():
        return False
    if bigrams(text) & held_out_bigrams():
        return False
    words = f" {' '.join(_words(text))} "
    return not any(f" {h} " in words for h in held_out_phrases() if h.replace("|", "").strip())
