"""English descriptions written from a clip's labels and its measured motion, with held-out test phrasings.

Every phrase bank is split in two: the training phrasings (verb phrases, sentence frames, connectors, some style
words and subjects) and a disjoint set used only for `test_sentences`, so no test sentence is ever a training one.
Sentences are lower case letters, spaces and commas only. Choices are drawn from a numpy Generator, so a seed
fixes them. The banks are `phrases`' (read from tables/bandai_phrases.json); their names stay importable from here.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np

from kinetext.data.corpus.extra_phrases import EXTRA_VERB_PHRASES, usable
from kinetext.data.corpus.phrases import (
    FRAMES,
    SEQ_CONNECTORS,
    STYLES,
    SUBJECT_NOUNS,
    SUBJECTS_PLAIN,
    SUPER_FRAMES,
    TRAVEL_WORDS,
    VERB_PHRASES,
    bandai_words,
    hand_words,
    turn_words,
)
from kinetext.data.corpus.rules import Direction

ALLOWED = re.compile(r"^[a-z]+( [a-z]+|, [a-z]+)*$")


@dataclass(frozen=True)
class Motif:
    """What one clip shows, as the sentences need it: content label, style label, measured direction and hand."""

    content: str
    style: str
    direction: Direction
    hand: str  # "left", "right", "both" or ""


def article(word: str) -> str:
    """The indefinite article of `word` ("an" before a vowel letter, "a" otherwise)."""
    return "an" if word[:1] in "aeiou" else "a"


EXTRA = "extra"  # the part of the extra training bank: its verb phrases, the training bank's other words


def fill_part(part: str) -> str:
    """The bank of subjects, styles, directions and frames a `part` uses ("extra" uses the training one)."""
    return "train" if part == EXTRA else part


def verb_phrases(m: Motif, part: str) -> list[tuple[str, str]]:
    """All (present, gerund) verb phrases for a motif from the `part` ("train", "test" or "extra") bank, filled
    in; the extra bank (`extra_phrases.EXTRA_VERB_PHRASES`, filtered by `extra_phrases.usable`) may have none."""
    if m.content not in VERB_PHRASES:
        raise ValueError(f"no phrasings for content label {m.content!r}")
    bank = VERB_PHRASES[m.content][part] if part != EXTRA else extra_bank(m.content)
    part = fill_part(part)
    travel = TRAVEL_WORDS[m.direction.travel][part]
    turn = turn_words(m.direction)[part] if m.direction.turn else [""]
    hands = hand_words(m.hand)
    out: list[tuple[str, str]] = []
    for present, gerund in bank:
        for d in travel if "{dir}" in present else [""]:
            for t in turn if "{turn}" in present else [""]:
                fill = {"dir": d, "turn": t, **hands}
                out.append((_clean(present.format(**fill)), _clean(gerund.format(**fill))))
    return list(dict.fromkeys(out))


def _clean(s: str) -> str:
    s = re.sub(r"\s+", " ", s.replace(" ,", ",")).strip().lower()
    return s


def _style_words(style: str, part: str) -> dict[str, list[str]]:
    if style not in STYLES:
        raise ValueError(f"no phrasings for style label {style!r}")
    return {k: v[part] for k, v in STYLES[style].items()}


def single_sentences(m: Motif, part: str, n: int, rng: np.random.Generator, max_tries: int = 200) -> list[str]:
    """n distinct sentences for one clip from the `part` bank ("train", "test" or "extra"), drawn with `rng`
    (fewer, or none, where the bank has fewer)."""
    vps = verb_phrases(m, part)
    part = fill_part(part)
    sw = _style_words(m.style, part)
    if not vps:
        return []
    subjects = SUBJECTS_PLAIN[part] + (SUBJECTS_PLAIN["train"] if part == "test" else [])
    nouns = SUBJECT_NOUNS[part] + (SUBJECT_NOUNS["train"] if part == "test" else [])
    frames = [f for f in FRAMES[part] if "{adj}" not in f or any(sw["adj"])]
    out: list[str] = []
    for _ in range(max_tries):
        if len(out) >= n:
            break
        frame = frames[rng.integers(len(frames))]
        adv = sw["adv"][rng.integers(len(sw["adv"]))]
        if " " in adv and frame == "{subj} {adv} {vp}":
            frame = "{subj} {vp} {adv}"  # "someone walks forward in a masculine way", not before the verb
        adj = sw["adj"][rng.integers(len(sw["adj"]))]
        noun = nouns[rng.integers(len(nouns))]
        asubj = f"{article(adj)} {adj} {noun}" if adj else f"{article(noun)} {noun}"
        s = frame.format(
            subj=subjects[rng.integers(len(subjects))],
            asubj=asubj,
            vp=vps[rng.integers(len(vps))][0],
            adv=adv,
            phrase=sw["phrase"][rng.integers(len(sw["phrase"]))],
            adj=adj,
        )
        s = check_sentence(_clean(s))
        if s not in out:
            out.append(s)
    return out


def clause(m: Motif, part: str, rng: np.random.Generator, with_style: bool = True, gerund: bool = False) -> str:
    """One subject-less clause for a motif, e.g. "happily walks forward" (a composition's building block)."""
    vps = verb_phrases(m, part)
    vp = vps[rng.integers(len(vps))][1 if gerund else 0]
    adv = _style_words(m.style, part)["adv"]
    if not with_style:
        return vp
    a = adv[rng.integers(len(adv))]
    before = rng.random() < 0.5 and not gerund and " " not in a  # "happily walks", but "walks in a masculine way"
    return _clean(f"{a} {vp}" if before else f"{vp} {a}")


def subject(part: str, rng: np.random.Generator) -> str:
    pool = SUBJECTS_PLAIN[part] + (SUBJECTS_PLAIN["train"] if part == "test" else [])
    return pool[rng.integers(len(pool))]


def pick(pool: list[str], n: int, rng: np.random.Generator) -> list[str]:
    """n distinct sentences from a pool (all of it when smaller), in a seeded order."""
    if not pool:
        return []
    idx = rng.choice(len(pool), size=min(n, len(pool)), replace=False)
    return [pool[i] for i in idx]


def sequential_sentence(motifs: list[Motif], part: str, rng: np.random.Generator) -> tuple[str, list[str]]:
    """A sentence for 2-3 clips played in order, plus one sentence per segment."""
    if len(motifs) not in (2, 3):
        raise ValueError(f"sequential sentences need 2 or 3 clips, got {len(motifs)}")
    clauses = [clause(m, part, rng) for m in motifs]
    template = SEQ_CONNECTORS[part][len(motifs)]
    t = template[rng.integers(len(template))]
    subj = subject(part, rng)
    full = f"{subj} " + t.format(a=clauses[0], b=clauses[1], c=clauses[2] if len(clauses) > 2 else "")
    segs = [_clean(f"{subj} {c}") for c in clauses]
    return check_sentence(_clean(full)), [check_sentence(x) for x in segs]


def superimposed_sentence(loco: Motif, hand: Motif, part: str, rng: np.random.Generator) -> str:
    """A sentence for the upper body of `hand` over the lower body of `loco` (one style: the locomotion's)."""
    lv = [v for v in verb_phrases(loco, part) if " while " not in v[0]] or verb_phrases(loco, part)
    hv = verb_phrases(hand, part)
    lp, lg = lv[rng.integers(len(lv))]
    hp, hg = hv[rng.integers(len(hv))]
    adv = _style_words(loco.style, part)["adv"]
    a = adv[rng.integers(len(adv))]
    frames = SUPER_FRAMES[part]
    f = frames[rng.integers(len(frames))]
    s = f.format(subj=subject(part, rng), hand=hp, hand_g=hg, loco=f"{lp} {a}", loco_g=f"{lg} {a}")
    return check_sentence(_clean(s))


def check_sentence(s: str) -> str:
    """Return `s` if it is plain lower-case English words, commas and spaces; raise ValueError otherwise."""
    if not ALLOWED.match(s):
        raise ValueError(f"sentence has characters outside [a-z ,]: {s!r}")
    return s


def bank_words(part: str) -> frozenset[str]:
    """Every word the `part` ("train" or "test") banks can put in a sentence (`phrases.bandai_words`)."""
    return bandai_words(part)


def extra_bank(content: str) -> list[tuple[str, str]]:
    """The extra bank's verb phrases for `content` that hold nothing held out (`extra_phrases.usable`)."""
    return [pair for pair in EXTRA_VERB_PHRASES.get(content, []) if all(usable(p) for p in pair)]
