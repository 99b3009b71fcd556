"""Sentence -> words: the unit that gets one feature vector each, and the one rule for what a sentence may be.

`validate_sentence(s)` is the rule every entry point shares (the encoders through `split_words`, generation, the
dataset readers): NFC-normalised; invisible format/control characters (zero-width space, BOM, NUL, ...) are
dropped, tabs and newlines count as spaces and runs of spaces become one; lone surrogates (not text) are refused;
the result must hold at least one letter (any script) and at most MAX_SENTENCE_CHARS characters. Other languages
and emoji are accepted: the words go to the encoder as they are (MiniLM/BERT give unknown pieces `[UNK]`, GloVe its
zero out-of-vocabulary vector), since the model was trained on English and cannot do better than that.

Words: split on whitespace (the official code's rule), then strip punctuation from both ends of every word and
drop words that are punctuation only. Inner apostrophes and hyphens stay ("doesn't", "counter-clockwise" are one
word). Case is kept; each encoder decides (MiniLM's tokenizer lower-cases, bert-large-cased does not, GloVe
lower-cases).
"""

from __future__ import annotations

import string
import unicodedata
from collections.abc import Iterable

PUNCT = string.punctuation + "\u2018\u2019\u201c\u201d\u2013\u2014\u2026"
# The longest KIT-ML / Bandai training sentences are well under 300 characters; 1,000 leaves room for
# multi-clause prompts while staying far below the 512-token limit of the BERT-family encoders.
MAX_SENTENCE_CHARS = 1000


class SentenceError(ValueError):
    """A sentence cannot be used; the one-line message says why and shows (the start of) the sentence."""


class EmptySentenceError(SentenceError):
    """The sentence has no words: empty, blank, invisible characters or punctuation only."""


def _show(sentence: str, n: int = 60) -> str:
    return repr(sentence if len(sentence) <= n else sentence[:n] + "...")


def validate_sentence(sentence: object, max_chars: int = MAX_SENTENCE_CHARS) -> str:
    """The cleaned sentence (see the module docstring), or SentenceError saying what is wrong with it."""
    if not isinstance(sentence, str):
        raise SentenceError(f"sentence must be a str, got {type(sentence).__name__}: {_show(repr(sentence))}")
    if len(sentence) > 4 * max_chars:  # refuse before normalising a huge input
        raise SentenceError(f"sentence is {len(sentence)} characters long, at most {max_chars} are allowed")
    for i, ch in enumerate(sentence):
        if "\ud800" <= ch <= "\udfff":
            raise SentenceError(f"sentence is not valid Unicode text (lone surrogate U+{ord(ch):04X} at {i})")
    text = unicodedata.normalize("NFC", sentence)
    # invisible format/control characters are no words and no tokenizer keeps them; whitespace ones are spaces
    text = "".join(ch for ch in text if ch.isspace() or unicodedata.category(ch) not in ("Cf", "Cc"))
    text = " ".join(text.split())
    if not any(w.strip(PUNCT) for w in text.split()):
        raise EmptySentenceError(f"empty sentence (no words after removing punctuation): {_show(sentence)}")
    if len(text) > max_chars:
        raise SentenceError(f"sentence is {len(text)} characters long, at most {max_chars} are allowed")
    if not any(ch.isalpha() for ch in text):
        raise SentenceError(f"sentence has no letters (only digits, symbols or emoji): {_show(sentence)}")
    return text


def split_words(sentence: str) -> list[str]:
    """The words of `sentence`; SentenceError (a ValueError) if `validate_sentence` refuses it."""
    words = [w.strip(PUNCT) for w in validate_sentence(sentence).split()]
    return [w for w in words if w]


_MIRROR_WORDS = {
    "left": "right",
    "leftwards": "rightwards",
    "leftward": "rightward",
    "clockwise": "counterclockwise",
    "counter-clockwise": "clockwise",
    "anticlockwise": "clockwise",
    "anti-clockwise": "clockwise",
}
_MIRROR_WORDS.update({v: k for k, v in list(_MIRROR_WORDS.items()) if v not in _MIRROR_WORDS})


VOCABULARY_MIN_COUNT = 2  # a word counts as known to a model when this many of its training sentences hold it


def word_counts(sentences: Iterable[str], min_count: int = VOCABULARY_MIN_COUNT) -> dict[str, int]:
    """{lower-case word: sentences holding it} over `sentences` (words as `split_words` gives them), words held by
    at least `min_count`: a checkpoint's training vocabulary (header field "vocabulary", `kinetext.text.lexicon`)."""
    counts: dict[str, int] = {}
    for s in sentences:
        for w in {w.lower() for w in split_words(s)}:
            counts[w] = counts.get(w, 0) + 1
    return {w: c for w, c in sorted(counts.items()) if c >= min_count}


def mirror_sentence(sentence: str) -> str:
    """The sentence of a left/right mirrored motion: "left" <-> "right" (and -wards, clockwise <->
    counterclockwise) exchanged word by word, case and punctuation kept; other words unchanged."""
    out = []
    for token in sentence.split(" "):
        core = token.strip(PUNCT)
        swap = _MIRROR_WORDS.get(core.lower())
        if swap is None or not core:
            out.append(token)
            continue
        if core.isupper():
            swap = swap.upper()
        elif core[0].isupper():
            swap = swap[0].upper() + swap[1:]
        i = token.index(core)
        out.append(token[:i] + swap + token[i + len(core) :])
    return " ".join(out)


# A modifier that may stand before or after the clause it modifies ("in a relaxed way", "slowly", "looking sad"):
# an adverb in -ly, or a phrase opened by one of these (kinetext's rule for `rotate_sentence`).
_MODIFIER_OPENERS = frozenset({"in", "with", "without", "like", "full", "looking", "at", "as", "on"})
MAX_MODIFIER_WORDS = 5


def _is_modifier(part: str) -> bool:
    words = [w.strip(PUNCT).lower() for w in part.split()]
    words = [w for w in words if w]
    if not words or len(words) > MAX_MODIFIER_WORDS:
        return False
    if words[0] in _MODIFIER_OPENERS:
        return True
    return all(w.endswith("ly") or w == "and" for w in words)  # "slowly", "slowly and stiffly"


def rotate_sentence(sentence: str) -> str:
    """The sentence with its one comma-separated modifier moved to the other end of its clause: "a man walks, in a
    relaxed way" <-> "in a relaxed way, a man walks"; "normally, a man walks" <-> "a man walks, normally". Only a
    sentence of one comma whose one side is a modifier (`_is_modifier`) and the other is not changes; the first
    letter's case stays with the sentence's start, a final full stop stays at the end. Other sentences (sequences
    such as "walks, then waves", lists) come back unchanged."""
    text = sentence.strip()
    end = text[-1] if text[-1:] in ".!?" else ""
    body = text[: len(text) - len(end)]
    if body.count(",") != 1 or any(c in body for c in ";:.!?"):
        return sentence
    head, tail = (p.strip() for p in body.split(","))
    if not head or not tail or _is_modifier(head) == _is_modifier(tail):
        return sentence
    capital = head[:1].isupper()
    first = head.split()[0]
    if capital and not (len(first) > 1 and first.isupper()):  # "A person walks" -> "..., a person walks"
        head = head[0].lower() + head[1:]
    if capital:
        tail = tail[0].upper() + tail[1:]
    return f"{tail}, {head}{end}"
