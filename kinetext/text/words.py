"""Sentence -> words: the unit that gets one feature vector each.

Rule: drop invisible format/control characters, split on whitespace (the official code's rule), then strip
punctuation from both ends of every word and drop words that are punctuation only. Inner apostrophes and hyphens
stay ("doesn't", "counter-clockwise" are one word). Case is kept; each encoder decides (MiniLM's tokenizer
lower-cases, bert-large-cased does not, GloVe lower-cases).
"""

from __future__ import annotations

import string
import unicodedata

_PUNCT = string.punctuation + "\u2018\u2019\u201c\u201d\u2013\u2014\u2026"


def split_words(sentence: str) -> list[str]:
    """The words of `sentence`; ValueError if it has none (empty, blank or punctuation only)."""
    if not isinstance(sentence, str):
        raise ValueError(f"sentence must be a str, got {type(sentence).__name__}: {sentence!r}")
    text = unicodedata.normalize("NFC", sentence)
    # invisible format/control characters (zero-width space, BOM, ...) are no words and no tokenizer keeps them
    text = "".join(ch for ch in text if ch.isspace() or unicodedata.category(ch) not in ("Cf", "Cc"))
    words = [w.strip(_PUNCT) for w in text.split()]
    words = [w for w in words if w]
    if not words:
        raise ValueError(f"empty sentence (no words after removing punctuation): {sentence!r}")
    return words
