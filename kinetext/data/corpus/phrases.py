"""The phrase banks the corpus writes sentences from, read from tables/bandai_phrases.json and
tables/cmu_phrases.json, and the words each part of them can put in a sentence.

Every bank is split in two: "train" (the training phrasings) and "test" (the held-out ones, used only for test
sentences). `sentences` writes Bandai's sentences from these banks, `cmu` CMU's; `extra_phrases` filters its bank
against the held-out words (`bandai_words`, `cmu_words`). The turn and hand words are templates on the measured side
or hand, so they are code.
"""

from __future__ import annotations

import re

from kinetext.data.corpus import tables
from kinetext.data.corpus.rules import Direction
from kinetext.data.corpus.tables import TEXT, fields, int_keys, list_of, mapping, pair_of, split

VP = tuple[str, str]  # (present, gerund) verb phrase template

_WORDS = split(list_of(TEXT))
_BANDAI = tables.load(
    "bandai_phrases",
    {
        "SUBJECTS_PLAIN": _WORDS,
        "SUBJECT_NOUNS": _WORDS,
        "STYLES": mapping(fields(adj=_WORDS, adv=_WORDS, phrase=_WORDS)),
        "TRAVEL_WORDS": mapping(_WORDS),
        "VERB_PHRASES": mapping(split(list_of(pair_of(TEXT)))),
        "VERB_PHRASE_ALIASES": mapping(TEXT),
        "FRAMES": _WORDS,
        "SEQ_CONNECTORS": split(int_keys(list_of(TEXT))),
        "SUPER_FRAMES": _WORDS,
    },
)
_CMU = tables.load("cmu_phrases", {"CMU_VERBS": mapping(_WORDS), "CONNECTORS": _WORDS})

SUBJECTS_PLAIN: dict[str, list[str]] = _BANDAI["SUBJECTS_PLAIN"]
SUBJECT_NOUNS: dict[str, list[str]] = _BANDAI["SUBJECT_NOUNS"]
# style -> {"adj", "adv", "phrase"} -> {"train": [...], "test": [...]}
STYLES: dict[str, dict[str, dict[str, list[str]]]] = _BANDAI["STYLES"]
# measured travel direction ("forward", "backward-left", ..., "" on the spot) -> words
TRAVEL_WORDS: dict[str, dict[str, list[str]]] = _BANDAI["TRAVEL_WORDS"]
# content -> (present, gerund) templates; placeholders {dir} travel words, {turn} turn words, {hand}/{arm}/{with}
VERB_PHRASES: dict[str, dict[str, list[VP]]] = _BANDAI["VERB_PHRASES"]
for _alias, _source in _BANDAI["VERB_PHRASE_ALIASES"].items():
    if _source not in VERB_PHRASES:
        raise tables.TableError(
            f"tables/bandai_phrases.json: VERB_PHRASE_ALIASES[{_alias!r}]: no VERB_PHRASES for {_source!r}"
        )
    VERB_PHRASES[_alias] = VERB_PHRASES[_source]
# Sentence frames for one clip. {subj}: plain subject, {asubj}: subject with the style adjective,
# {vp}: verb phrase, {adv}: style adverb, {phrase}: trailing style phrase, {adj}: style adjective.
FRAMES: dict[str, list[str]] = _BANDAI["FRAMES"]
SEQ_CONNECTORS: dict[str, dict[int, list[str]]] = _BANDAI["SEQ_CONNECTORS"]  # part -> number of clips -> templates
SUPER_FRAMES: dict[str, list[str]] = _BANDAI["SUPER_FRAMES"]
# CMU's contents that Bandai's bank lacks -> present-tense verb phrases; the connectors between its clauses.
CMU_VERBS: dict[str, dict[str, list[str]]] = _CMU["CMU_VERBS"]
CONNECTORS: dict[str, list[str]] = _CMU["CONNECTORS"]


def turn_words(d: Direction) -> dict[str, list[str]]:
    """The {turn} words of a measured direction (its turn side), per part."""
    side = d.turn
    if d.turn_around:
        return {
            "train": [f"around to the {side}", f"around towards the {side}"],
            "test": [f"all the way round to the {side}"],
        }
    return {"train": [f"to the {side}", f"towards the {side}"], "test": [f"{side}wards", f"off to the {side}"]}


def hand_words(hand: str) -> dict[str, str]:
    """The {hand}, {arm} and {with} words of the measured moving hand ("left", "right", "both" or "")."""
    if hand == "both":
        return {"hand": "both hands", "arm": "both arms", "with": "with both hands"}
    if hand in ("left", "right"):
        return {"hand": f"the {hand} hand", "arm": f"the {hand} arm", "with": f"with the {hand} hand"}
    return {"hand": "a hand", "arm": "an arm", "with": ""}


def bandai_words(part: str) -> frozenset[str]:
    """Every word Bandai's `part` ("train" or "test") banks can put in a sentence: verb phrases, directions, turns,
    styles, subjects, frames, connectors (`extra_phrases.usable` compares the two)."""
    dirs = [Direction(t, s, a, False) for t in TRAVEL_WORDS for s in ("", "left", "right") for a in (False, True)]
    texts = [p for v in VERB_PHRASES.values() for pair in v[part] for p in pair]
    texts += [w for v in TRAVEL_WORDS.values() for w in v[part]]
    texts += [w for d in dirs if d.turn for w in turn_words(d)[part]]
    texts += [w for st in STYLES.values() for kind in st.values() for w in kind[part]]
    texts += [w for hand in ("left", "right", "both", "") for w in hand_words(hand).values()]  # either part's
    texts += SUBJECTS_PLAIN[part] + SUBJECT_NOUNS[part] + list(FRAMES[part]) + list(SUPER_FRAMES[part])
    texts += [c for cs in SEQ_CONNECTORS[part].values() for c in cs]
    return frozenset(w for t in texts for w in re.findall(r"[a-z]+", re.sub(r"\{\w+\}", " ", t).lower()))


def cmu_words(part: str) -> frozenset[str]:
    """Every word CMU's `part` ("train" or "test") verbs and connectors can put in a sentence."""
    texts = [v for b in CMU_VERBS.values() for v in b[part]] + CONNECTORS[part]
    return frozenset(w for t in texts for w in re.findall(r"[a-z]+", t))
