"""English descriptions written from a clip's labels and its measured motion, with held-out test phrasings.

Every phrase bank is split in two: the training phrasings (verb phrases, sentence frames, connectors, some style
words and subjects) and a disjoint set used only for `test_sentences`, so no test sentence is ever a training one.
Sentences are lower case letters, spaces and commas only. Choices are drawn from a numpy Generator, so a seed
fixes them.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np

from kinetext.data.corpus.rules import Direction

ALLOWED = re.compile(r"^[a-z]+( [a-z]+|, [a-z]+)*$")


@dataclass(frozen=True)
class Motif:
    """What one clip shows, as the sentences need it: content label, style label, measured direction and hand."""

    content: str
    style: str
    direction: Direction
    hand: str  # "left", "right", "both" or ""


# ---- subjects and styles ---------------------------------------------------------------------------------------
SUBJECTS_PLAIN = {"train": ["a person", "someone", "a man", "a woman", "a character"], "test": ["a human", "a figure"]}
SUBJECT_NOUNS = {"train": ["person", "man", "woman", "character"], "test": ["human", "figure"]}

# style -> (adjectives, adverbs, trailing phrases), each {"train": [...], "test": [...]}.
_S = dict[str, list[str]]


def _style(adj: tuple[list[str], list[str]], adv: tuple[list[str], list[str]], phr: tuple[list[str], list[str]]):
    return {
        "adj": {"train": adj[0], "test": adj[1]},
        "adv": {"train": adv[0], "test": adv[1]},
        "phrase": {"train": phr[0], "test": phr[1]},
    }


STYLES: dict[str, dict[str, _S]] = {
    "normal": _style(
        ([""], [""]), (["normally", "casually"], ["calmly"]), (["in a relaxed way"], ["in an ordinary way"])
    ),
    "happy": _style(
        (["happy", "cheerful"], ["joyful"]),
        (["happily", "cheerfully"], ["joyfully"]),
        (["looking happy"], ["in a good mood"]),
    ),
    "sad": _style((["sad", "unhappy"], ["gloomy"]), (["sadly"], ["gloomily"]), (["looking sad"], ["in low spirits"])),
    "angry": _style(
        (["angry", "furious"], ["annoyed"]), (["angrily", "furiously"], ["crossly"]), (["looking angry"], ["in a rage"])
    ),
    "proud": _style((["proud"], ["haughty"]), (["proudly"], ["haughtily"]), (["with pride"], ["chest out"])),
    "not-confident": _style(
        (["timid", "unsure"], ["hesitant"]),
        (["timidly", "nervously"], ["hesitantly"]),
        (["without confidence"], ["looking unsure of themselves"]),
    ),
    "masculinity": _style(
        (["masculine", "manly"], ["macho"]),
        (["in a masculine way"], ["in a macho way"]),
        (["in a manly manner"], ["like a tough guy"]),
    ),
    "masculine": _style(
        (["masculine", "manly"], ["macho"]),
        (["in a masculine way"], ["in a macho way"]),
        (["in a manly manner"], ["like a tough guy"]),
    ),
    "feminine": _style(
        (["feminine", "graceful"], ["dainty"]),
        (["gracefully", "in a feminine way"], ["daintily"]),
        (["in a feminine manner"], ["with feminine grace"]),
    ),
    "childish": _style(
        (["childish", "playful"], ["childlike"]),
        (["childishly", "playfully"], ["impishly"]),
        (["like a child"], ["like a little kid"]),
    ),
    "old": _style(
        (["old", "elderly"], ["frail"]),
        (["slowly and stiffly"], ["feebly"]),
        (["like an old person"], ["bent with age"]),
    ),
    "elderly": _style(
        (["elderly", "old"], ["frail"]),
        (["slowly and stiffly"], ["feebly"]),
        (["like an elderly person"], ["bent with age"]),
    ),
    "tired": _style(
        (["tired", "weary"], ["worn out"]),
        (["wearily", "tiredly"], ["sluggishly"]),
        (["looking exhausted"], ["out of energy"]),
    ),
    "exhausted": _style(
        (["exhausted", "tired"], ["worn out"]),
        (["wearily", "tiredly"], ["sluggishly"]),
        (["looking exhausted"], ["out of energy"]),
    ),
    "active": _style(
        (["energetic", "lively"], ["vigorous"]),
        (["energetically", "briskly"], ["vigorously"]),
        (["full of energy"], ["with lots of pep"]),
    ),
    "musical": _style(
        (["theatrical"], ["showy"]),
        (["theatrically", "rhythmically"], ["showily"]),
        (["as if in a musical"], ["like a stage performer"]),
    ),
    "giant": _style(
        (["giant", "huge"], ["towering"]),
        (["heavily", "ponderously"], ["lumberingly"]),
        (["like a giant"], ["like a heavy colossus"]),
    ),
    "chimpira": _style(
        (["thuggish", "cocky"], ["swaggering"]),
        (["cockily", "with a swagger"], ["brashly"]),
        (["like a street thug"], ["like a punk looking for trouble"]),
    ),
    "youthful": _style(
        (["youthful", "young"], ["spry"]),
        (["youthfully", "spiritedly"], ["spryly"]),
        (["full of youth"], ["like a teenager"]),
    ),
}

# ---- direction words (measured) ---------------------------------------------------------------------------------
TRAVEL_WORDS: dict[str, dict[str, list[str]]] = {
    "forward": {"train": ["forward", "straight ahead", "ahead"], "test": ["forwards", "in a straight line"]},
    "backward": {"train": ["backward", "backwards"], "test": ["in reverse"]},
    "left": {"train": ["to the left", "sideways to the left"], "test": ["leftwards"]},
    "right": {"train": ["to the right", "sideways to the right"], "test": ["rightwards"]},
    "forward-left": {
        "train": ["forward and to the left", "diagonally to the left"],
        "test": ["forward at an angle to the left", "diagonally forward and left"],
    },
    "forward-right": {
        "train": ["forward and to the right", "diagonally to the right"],
        "test": ["forward at an angle to the right", "diagonally forward and right"],
    },
    "backward-left": {"train": ["backward and to the left"], "test": ["back at an angle to the left"]},
    "backward-right": {"train": ["backward and to the right"], "test": ["back at an angle to the right"]},
    "": {"train": ["on the spot"], "test": ["in place"]},
}


def _turn_words(d: Direction) -> dict[str, list[str]]:
    side = d.turn
    if d.turn_around:
        return {
            "train": [f"around to the {side}", f"around towards the {side}"],
            "test": [f"all the way round to the {side}"],
        }
    return {"train": [f"to the {side}", f"towards the {side}"], "test": [f"{side}wards", f"off to the {side}"]}


def _hand_words(hand: str) -> dict[str, str]:
    if hand == "both":
        return {"hand": "both hands", "arm": "both arms", "with": "with both hands"}
    if hand in ("left", "right"):
        return {"hand": f"the {hand} hand", "arm": f"the {hand} arm", "with": f"with the {hand} hand"}
    return {"hand": "a hand", "arm": "an arm", "with": ""}


# ---- verb phrases: (present, gerund) templates per content --------------------------------------------------------
# Placeholders: {dir} travel words, {turn} turn words, {hand}/{arm}/{with} hand words.
VP = tuple[str, str]
VERB_PHRASES: dict[str, dict[str, list[VP]]] = {
    "walk": {
        "train": [
            ("walks {dir}", "walking {dir}"),
            ("strolls {dir}", "strolling {dir}"),
            ("takes a walk {dir}", "taking a walk {dir}"),
            ("goes {dir} on foot", "going {dir} on foot"),
            ("moves {dir} at a walking pace", "moving {dir} at a walking pace"),
            ("paces {dir}", "pacing {dir}"),
        ],
        "test": [("ambles {dir}", "ambling {dir}"), ("steps {dir} on foot", "stepping {dir} on foot")],
    },
    "run": {
        "train": [
            ("runs {dir}", "running {dir}"),
            ("jogs {dir}", "jogging {dir}"),
            ("runs along {dir}", "running along {dir}"),
            ("moves {dir} at a run", "moving {dir} at a run"),
            ("runs quickly {dir}", "running quickly {dir}"),
        ],
        "test": [("trots {dir}", "trotting {dir}"), ("hurries {dir} at a jog", "hurrying {dir} at a jog")],
    },
    "dash": {
        "train": [
            ("sprints {dir}", "sprinting {dir}"),
            ("dashes {dir}", "dashing {dir}"),
            ("runs very fast {dir}", "running very fast {dir}"),
            ("races {dir}", "racing {dir}"),
            ("rushes {dir} at full speed", "rushing {dir} at full speed"),
        ],
        "test": [("bolts {dir}", "bolting {dir}"), ("charges {dir} flat out", "charging {dir} flat out")],
    },
    "walk-back": {
        "train": [
            ("walks {dir}", "walking {dir}"),
            ("steps {dir}", "stepping {dir}"),
            ("moves {dir} on foot", "moving {dir} on foot"),
            ("retreats {dir} step by step", "retreating {dir} step by step"),
            ("proceeds {dir}", "proceeding {dir}"),
        ],
        "test": [("backs away {dir}", "backing away {dir}"), ("paces {dir}", "pacing {dir}")],
    },
    "walk-left": {
        "train": [
            ("walks {dir}", "walking {dir}"),
            ("heads {dir} on foot", "heading {dir} on foot"),
            ("strolls {dir}", "strolling {dir}"),
            ("takes some steps {dir}", "taking some steps {dir}"),
            ("proceeds {dir}", "proceeding {dir}"),
        ],
        "test": [("ambles {dir}", "ambling {dir}"), ("wanders {dir}", "wandering {dir}")],
    },
    "walk-turn-left": {
        "train": [
            ("walks and turns {turn}", "walking and turning {turn}"),
            ("turns {turn} while walking", "turning {turn} while walking"),
            ("walks and makes a turn {turn}", "walking and making a turn {turn}"),
            ("walks in a curve {turn}", "walking in a curve {turn}"),
            ("takes a turn {turn} on foot", "taking a turn {turn} on foot"),
        ],
        "test": [
            ("strolls and veers {turn}", "strolling and veering {turn}"),
            ("changes direction {turn} mid walk", "changing direction {turn} mid walk"),
        ],
    },
    "raise-up-both-hands": {
        "train": [
            ("raises {hand}", "raising {hand}"),
            ("lifts {arm} up", "lifting {arm} up"),
            ("puts {hand} up", "putting {hand} up"),
            ("holds {arm} up in the air", "holding {arm} up in the air"),
            ("reaches up with {hand}", "reaching up with {hand}"),
        ],
        "test": [
            ("throws {arm} into the air", "throwing {arm} into the air"),
            ("hoists {arm} overhead", "hoisting {arm} overhead"),
        ],
    },
    "wave-both-hands": {
        "train": [
            ("waves {with}", "waving {with}"),
            ("waves {hand}", "waving {hand}"),
            ("waves hello {with}", "waving hello {with}"),
            ("gives a wave {with}", "giving a wave {with}"),
            ("waves {hand} in the air", "waving {hand} in the air"),
        ],
        "test": [
            ("signals {with} by waving", "signalling {with} by waving"),
            ("greets someone by waving {hand}", "greeting someone by waving {hand}"),
        ],
    },
    "bye": {
        "train": [
            ("waves goodbye {with}", "waving goodbye {with}"),
            ("says goodbye {with}", "saying goodbye {with}"),
            ("waves bye {with}", "waving bye {with}"),
            ("bids farewell {with}", "bidding farewell {with}"),
            ("gives a goodbye wave {with}", "giving a goodbye wave {with}"),
        ],
        "test": [
            ("signals farewell {with}", "signalling farewell {with}"),
            ("sends someone off {with}", "sending someone off {with}"),
        ],
    },
    "byebye": {
        "train": [
            ("waves goodbye {with}", "waving goodbye {with}"),
            ("waves bye bye {with}", "waving bye bye {with}"),
            ("says bye bye {with}", "saying bye bye {with}"),
            ("waves farewell eagerly {with}", "waving farewell eagerly {with}"),
            ("gives a big goodbye wave {with}", "giving a big goodbye wave {with}"),
        ],
        "test": [
            ("signals farewell {with}", "signalling farewell {with}"),
            ("sees someone off {with}", "seeing someone off {with}"),
        ],
    },
    "guide": {
        "train": [
            ("shows the way {with}", "showing the way {with}"),
            ("points the way {with}", "pointing the way {with}"),
            ("guides someone {with}", "guiding someone {with}"),
            ("gestures to show the way {with}", "gesturing to show the way {with}"),
            ("directs someone {with}", "directing someone {with}"),
        ],
        "test": [
            ("indicates a direction {with}", "indicating a direction {with}"),
            ("ushers someone along {with}", "ushering someone along {with}"),
        ],
    },
    "respond": {
        "train": [
            ("responds by raising {hand}", "responding by raising {hand}"),
            ("answers by putting {hand} up", "answering by putting {hand} up"),
            ("raises {hand} to reply", "raising {hand} to reply"),
            ("replies with a raised hand", "replying with a raised hand"),
            ("acknowledges someone {with}", "acknowledging someone {with}"),
        ],
        "test": [
            ("signals an answer {with}", "signalling an answer {with}"),
            ("lifts {hand} in reply", "lifting {hand} in reply"),
        ],
    },
    "call": {
        "train": [
            ("calls out to someone", "calling out to someone"),
            ("calls someone over", "calling someone over"),
            ("shouts to someone", "shouting to someone"),
            ("calls to somebody far away", "calling to somebody far away"),
            ("hails someone", "hailing someone"),
        ],
        "test": [
            ("yells to get attention", "yelling to get attention"),
            ("cries out to a friend", "crying out to a friend"),
        ],
    },
    "bow": {
        "train": [
            ("bows", "bowing"),
            ("takes a bow", "taking a bow"),
            ("bows politely", "bowing politely"),
            ("bends forward in a bow", "bending forward in a bow"),
            ("makes a bow", "making a bow"),
        ],
        "test": [
            ("bows down respectfully", "bowing down respectfully"),
            ("lowers the head and upper body in a bow", "lowering the head and upper body in a bow"),
        ],
    },
    "punch": {
        "train": [
            ("punches", "punching"),
            ("throws punches", "throwing punches"),
            ("boxes", "boxing"),
            ("strikes with the fists", "striking with the fists"),
            ("jabs and punches", "jabbing and punching"),
        ],
        "test": [("hits out with the fists", "hitting out with the fists"), ("swings punches", "swinging punches")],
    },
    "kick": {
        "train": [
            ("kicks", "kicking"),
            ("throws kicks", "throwing kicks"),
            ("kicks with the legs", "kicking with the legs"),
            ("performs kicks", "performing kicks"),
            ("does a series of kicks", "doing a series of kicks"),
        ],
        "test": [
            ("lashes out with the feet", "lashing out with the feet"),
            ("strikes with the feet", "striking with the feet"),
        ],
    },
    "slash": {
        "train": [
            ("slashes with a sword", "slashing with a sword"),
            ("swings a sword", "swinging a sword"),
            ("slashes", "slashing"),
            ("cuts with a blade", "cutting with a blade"),
            ("attacks with a sword", "attacking with a sword"),
        ],
        "test": [("hacks with a blade", "hacking with a blade"), ("wields a sword", "wielding a sword")],
    },
    "dance-short": {
        "train": [
            ("dances", "dancing"),
            ("does a dance", "doing a dance"),
            ("performs a dance", "performing a dance"),
            ("dances to music", "dancing to music"),
            ("dances around", "dancing around"),
        ],
        "test": [("grooves to a beat", "grooving to a beat"), ("moves to the rhythm", "moving to the rhythm")],
    },
}
for _src, _dst in (
    ("walk-left", "walk-right"),
    ("walk-turn-left", "walk-turn-right"),
    ("dance-short", "dance-long"),
    ("raise-up-both-hands", "raise-up-left-hand"),
    ("raise-up-both-hands", "raise-up-right-hand"),
    ("wave-both-hands", "wave-left-hand"),
    ("wave-both-hands", "wave-right-hand"),
):
    VERB_PHRASES[_dst] = VERB_PHRASES[_src]

# Sentence frames for one clip. {subj}: plain subject, {asubj}: subject with the style adjective,
# {vp}: verb phrase, {adv}: style adverb, {phrase}: trailing style phrase.
FRAMES = {
    "train": ["{asubj} {vp}", "{subj} {adv} {vp}", "{subj} {vp} {adv}", "{subj} {vp}, {phrase}", "{adv}, {subj} {vp}"],
    "test": ["{phrase}, {subj} {vp}", "{subj} who is {adj} {vp}"],
}
SEQ_CONNECTORS = {
    "train": {
        2: ["{a}, then {b}", "{a} and then {b}", "{a}, after that {b}", "first {a}, then {b}"],
        3: ["{a}, then {b}, and finally {c}", "first {a}, then {b}, and then {c}", "{a}, then {b}, then {c}"],
    },
    "test": {2: ["{a}, next {b}", "{a}, afterwards {b}"], 3: ["{a}, next {b}, and lastly {c}"]},
}
SUPER_FRAMES = {
    "train": [
        "{subj} {hand} while {loco_g}",
        "{subj} {loco} while {hand_g}",
        "{subj} {loco} and {hand} at the same time",
    ],
    "test": ["{subj} {loco} and simultaneously {hand}", "{subj} {loco}, {hand_g} along the way"],
}


def _article(word: str) -> str:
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
    turn = _turn_words(m.direction)[part] if m.direction.turn else [""]
    hands = _hand_words(m.hand)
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
        asubj = f"{_article(adj)} {adj} {noun}" if adj else f"{_article(noun)} {noun}"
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
    """Every word the `part` ("train" or "test") banks can put in a sentence: verb phrases, directions, turns,
    styles, subjects, frames, connectors (`extra_phrases.usable` compares the two)."""
    dirs = [Direction(t, s, a, False) for t in TRAVEL_WORDS for s in ("", "left", "right") for a in (False, True)]
    texts = [p for v in VERB_PHRASES.values() for pair in v[part] for p in pair]
    texts += [w for v in TRAVEL_WORDS.values() for w in v[part]]
    texts += [w for d in dirs if d.turn for w in _turn_words(d)[part]]
    texts += [w for st in STYLES.values() for kind in st.values() for w in kind[part]]
    texts += [w for hand in ("left", "right", "both", "") for w in _hand_words(hand).values()]  # either part's
    texts += SUBJECTS_PLAIN[part] + SUBJECT_NOUNS[part] + list(FRAMES[part]) + list(SUPER_FRAMES[part])
    texts += [c for cs in SEQ_CONNECTORS[part].values() for c in cs]
    return frozenset(w for t in texts for w in re.findall(r"[a-z]+", re.sub(r"\{\w+\}", " ", t).lower()))


def extra_bank(content: str) -> list[tuple[str, str]]:
    """The extra bank's verb phrases for `content` that hold nothing held out (`extra_phrases.usable`)."""
    from kinetext.data.corpus.extra_phrases import EXTRA_VERB_PHRASES, usable

    return [pair for pair in EXTRA_VERB_PHRASES.get(content, []) if all(usable(p) for p in pair)]
