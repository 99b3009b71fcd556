"""The CMU text-motion corpus: CMU's own trial descriptions turned into content labels and sentences, KIT-ML's
human sentences where a trial has them, exclusions, splits by trial and the human-sentence test split.

`build_corpus(clips, seed, config) -> Corpus` is what `kinetext prepare --source cmu` calls. Each SourceClip's
labels carry "description" (CMU's text) and, for trials KIT-ML annotates, "kitml" (its sentences, joined by
" | "). `parse_description` maps a description onto the content vocabulary of kinetext.data.corpus.rules
(docs/data-card.md, "CMU"): one content per action clause, joined by ">" for multi-action descriptions. Its
tables (exclusions, clause rules, free verbs) are read from tables/cmu_descriptions.json, its verbs from
tables/cmu_phrases.json (`phrases`).
"""

from __future__ import annotations

import re
from collections import defaultdict
from dataclasses import dataclass

import numpy as np

from kinetext.data.corpus import rules, sentences, tables
from kinetext.data.corpus.common import clip_parts, stable_hash
from kinetext.data.corpus.extra_phrases import EXTRA_CMU_VERBS, usable
from kinetext.data.corpus.measure import measure
from kinetext.data.corpus.phrases import CMU_VERBS, CONNECTORS, cmu_words
from kinetext.data.corpus.tables import PATTERN, TEXT, list_of, mapping, pair_of, tuple_of
from kinetext.data.corpus.types import Corpus, CorpusConfig, CorpusItem, ExcludedClip, SourceClip
from kinetext.data.splits import assign_splits

SPLIT_NAMES = ("train", "val", "test")
KITML_TEST_SHARE = 0.25  # of the kept trials with a KIT-ML sentence, this share forms the test_kitml split
MAX_MULTI_SECONDS = 40.0  # a multi-action trial (its actions not aligned in time) longer than this is left out
MAX_ACTIONS = 4  # descriptions with more action clauses keep their first four
SAYS_NOTHING = "the description says nothing about the motion"
_TABLES = tables.load(
    "cmu_descriptions",
    {
        "EXCLUDE": tuple_of(pair_of(PATTERN, TEXT)),
        "COMPOUNDS": mapping(TEXT),
        "CLAUSE_RULES": tuple_of(pair_of(PATTERN, TEXT)),
        "WALK_REFINEMENTS": tuple_of(TEXT),
        "FREE_VERBS": list_of(TEXT),
        "IRREGULAR": mapping(TEXT),
    },
)
# Whole-description exclusions: (pattern, reason). A trial whose description says nothing (SAYS_NOTHING) is kept
# when KIT-ML has a sentence for it; calibration moves and two-person trials are left out even then.
EXCLUDE: tuple[tuple[str, str], ...] = _TABLES["EXCLUDE"]
if SAYS_NOTHING not in (why for _, why in EXCLUDE):
    raise tables.TableError(f"tables/cmu_descriptions.json: EXCLUDE: no exclusion gives the reason {SAYS_NOTHING!r}")
COMPOUNDS: dict[str, str] = _TABLES["COMPOUNDS"]  # compound words of the table, split before matching
CLAUSE_RULES: tuple[tuple[str, str], ...] = _TABLES["CLAUSE_RULES"]  # clause -> content, first match wins
# A "walk" whose motion contradicts a straight walk takes the first of these labels its motion fits.
WALK_REFINEMENTS: tuple[str, ...] = _TABLES["WALK_REFINEMENTS"]
IRREGULAR: dict[str, str] = _TABLES["IRREGULAR"]
# Verbs a clause outside the vocabulary may start with (as written, or as "-ing"); it is then phrased from its
# own words ("wash windows" -> "a person washes windows", content "other"). Other clauses are dropped.
FREE_VERBS = frozenset(_TABLES["FREE_VERBS"])


@dataclass(frozen=True)
class Action:
    content: str  # a label of rules.ALL_CONTENTS ("other": not in the vocabulary, `text` says what)
    text: str  # the clause as written (cleaned)
    side: str = ""  # "left"/"right" where the clause names a turn side


def _clean(desc: str) -> str:
    d = " ".join(desc.lower().replace("_", " ").split())
    for k, v in COMPOUNDS.items():
        d = d.replace(k, v)
    return d


def exclusion(desc: str) -> str | None:
    """Why a description leaves its trial out (calibration, two people, says nothing), or None."""
    d = _clean(desc)
    for pat, why in EXCLUDE:
        if re.search(pat, d):
            return why
    return None


def parse_description(desc: str) -> list[Action]:
    """CMU's description -> its action clauses in order, each with a content label. A prefix before " - " is a
    topic ("playground - climb, sit") unless nothing follows it. Clauses of words we cannot phrase are dropped."""
    d = _clean(desc)
    if " - " in d:
        head, _, tail = d.partition(" - ")
        d = tail if tail.strip() else head
        if "danc" in head and not re.search(r"danc", tail):
            d = f"dance, {tail}" if not tail.startswith("dance") else tail
    animal = re.fullmatch(r"([a-z][a-z ]*?) \(human subject\)", d)
    if animal:
        name = animal.group(1).split(" - ")[0].strip()
        text = "imitates various animals" if "animals" in name else f"moves like {sentences.article(name)} {name}"
        return [Action("other", text)] if re.fullmatch(r"[a-z ]+", text) else []
    d = re.sub(r"\([^)]*\)", " ", d)
    parts = [p.strip() for p in re.split(r",|;|/| then | and |\bwhile\b", d) if p.strip()]
    out: list[Action] = []
    for p in parts:
        p = re.sub(r"[^a-z0-9 ]", " ", p)
        p = " ".join(p.split())
        if not p:
            continue
        side = "left" if re.search(r"\bleft\b", p) else "right" if re.search(r"\bright\b", p) else ""
        content = "other"
        for pat, c in CLAUSE_RULES:
            if re.search(pat, p):
                content = c
                break
        if content == "walk" and re.search(r"\bturn|\bveer|\bcurve", p) and side:
            content = f"walk-turn-{side}"
        if content == "other":
            p = _free_clause(p)
            if p is None:
                continue
        if out and out[-1].content == "walk" and content == "turn" and side:
            out[-1] = Action(f"walk-turn-{side}", f"{out[-1].text} {p}", side)
            continue
        if out and out[-1].content == content and content != "other":
            continue  # "walk, walk slow" -> one walk
        out.append(Action(content, p, side))
    return out[:MAX_ACTIONS]


def _free_clause(p: str) -> str | None:
    """A clause outside the vocabulary, kept (as "-ing" or base form) when it starts with a FREE_VERBS verb."""
    if not re.fullmatch(r"[a-z]+( [a-z]+){0,5}", p):
        return None
    w = p.split()[0]
    if w in FREE_VERBS:
        return p
    if w.endswith("ing"):
        stem = w[:-3]
        for base in (stem, stem + "e", stem[:-1] if len(stem) > 2 and stem[-1] == stem[-2] else stem):
            if base in FREE_VERBS:
                return p
    return None


def _third_person(clause: str) -> str:
    if clause.startswith(("moves like", "imitates")):
        return clause
    words = clause.split()
    w = words[0]
    if w in IRREGULAR:
        v = IRREGULAR[w]
    elif w.endswith(("s", "sh", "ch", "x", "z", "o")):
        v = w + "es"
    elif w.endswith("y") and len(w) > 1 and w[-2] not in "aeiou":
        v = w[:-1] + "ies"
    elif w.endswith("ing"):
        v = "is " + w
    else:
        v = w + "s"
    return " ".join([v, *words[1:]]).replace(" self ", " themselves ").replace(" self", " themselves")


def _verb(a: Action, part: str, rng: np.random.Generator) -> str:
    bank = CMU_VERBS.get(a.content)
    if bank is None:
        return _third_person(a.text)
    pool = (extra_cmu_bank(a.content) or bank["train"]) if part == sentences.EXTRA else bank[part]
    v = pool[rng.integers(len(pool))]
    if a.content == "turn" and a.side:
        v = f"{v} to the {a.side}"
    elif a.content == "jump" and a.side and re.search(r"\bhop|\bfoot\b|\bleg\b", a.text):
        v = ["hops on the {s} foot", "hops on the {s} leg", "jumps on the {s} foot"][rng.integers(3)].format(s=a.side)
    elif a.content == "kick" and a.side:
        v = f"kicks with the {a.side} leg"
    return v


def bank_words(part: str) -> frozenset[str]:
    """Every word CMU's `part` ("train" or "test") verbs and connectors can put in a sentence (`phrases.cmu_words`)."""
    return cmu_words(part)


def extra_cmu_bank(content: str) -> list[str]:
    """The extra bank's verb phrases for a CMU-only content that use no held-out word."""
    return [v for v in EXTRA_CMU_VERBS.get(content, []) if usable(v)]


def description_sentences(actions: list[Action], part: str, n: int, rng: np.random.Generator) -> list[str]:
    """n distinct sentences for a sequence of actions ("a person climbs, then sits down, then ...")."""
    fill = sentences.fill_part(part)
    subjects = sentences.SUBJECTS_PLAIN[fill] + (sentences.SUBJECTS_PLAIN["train"] if fill == "test" else [])
    connectors = CONNECTORS[fill]
    out: list[str] = []
    for _ in range(n * 20):
        if len(out) >= n:
            break
        verbs = [_verb(a, part, rng) for a in actions]
        s = verbs[0]
        for v in verbs[1:]:
            s += connectors[rng.integers(len(connectors))] + v
        s = f"{subjects[rng.integers(len(subjects))]} {s}"
        s = " ".join(s.split()).replace(" ,", ",")
        if sentences.ALLOWED.match(s) and s not in out:
            out.append(s)
    return out


def _single_bandai_sentences(content: str, m, part: str, n: int, rng: np.random.Generator) -> list[str]:
    motif = sentences.Motif(content, "normal", rules.direction_of(m), rules.moving_hand(m))
    return sentences.single_sentences(motif, part, n, rng)


def _fitting_label(action: Action, described: Action, m, min_seconds: float) -> tuple[Action | None, str | None]:
    """The first label the motion `m` does not contradict: `action`'s own, then, where the description said "walk"
    (CMU's walks veer and turn), "walk" and its refinements by measured direction. (label, None) or (None, why)."""
    bad = rules.contradiction(action.content, m, min_seconds)
    if bad is None:
        return action, None
    if described.content == "walk":
        for alt in ("walk", *WALK_REFINEMENTS):
            if rules.contradiction(alt, m, min_seconds) is None:
                return Action(alt, described.text, described.side), None
    return None, bad


class _Kept:
    def __init__(self, clip: SourceClip, part_id: str, positions: np.ndarray, actions: list[Action], kit: list[str]):
        self.clip = clip
        self.id = part_id
        self.positions = positions
        self.actions = actions
        self.kit = kit
        self.content = ">".join(a.content for a in actions) if actions else "other"


def build_corpus(clips: list[SourceClip], seed: int, config: CorpusConfig | None = None) -> Corpus:
    """Describe, check, split (by trial) and hold out the KIT-ML test split. Deterministic for a seed."""
    config = config or CorpusConfig()
    if not clips:
        raise ValueError("build_corpus (cmu): no source clips")
    clips = sorted(clips, key=lambda c: c.id)
    fps = float(clips[0].motion.fps)
    excluded: list[ExcludedClip] = []
    kept: list[_Kept] = []
    trial_group: dict[str, str] = {}
    for c in clips:
        desc = c.labels.get("description", "")
        kit = [s for s in c.labels.get("kitml", "").split(" | ") if s]
        m = measure(c.motion.positions, fps)
        why = exclusion(desc)
        if why == SAYS_NOTHING and kit:
            why = None  # KIT-ML's sentence says what the trial shows
        actions = [] if why else parse_description(desc)
        described = actions[0] if actions else None  # the description's first action, before any refinement
        if why is None and not actions and not kit:
            why = f"the description names no action we can phrase: {desc!r}"
        if why is None and m.seconds < config.min_seconds:
            why = f"too short: {m.seconds:.2f} s < {config.min_seconds} s"
        if why is None and m.pose_motion_mm < rules.MIN_POSE_MOTION_MM:
            why = f"static: mean joint path {m.pose_motion_mm:.0f} mm < {rules.MIN_POSE_MOTION_MM:.0f} mm"
        if why is None and len(actions) == 1:
            fitting, bad = _fitting_label(actions[0], actions[0], m, config.min_seconds)
            if fitting is not None:
                actions = [fitting]
            if bad is not None:
                if not kit:
                    why = f"{desc!r}: {bad}"
                else:
                    actions = []  # the human sentence stays; the label the motion contradicts does not
        if why is None and len(actions) > 1 and m.seconds > MAX_MULTI_SECONDS and not kit:
            why = f"{len(actions)} actions over {m.seconds:.0f} s (> {MAX_MULTI_SECONDS:.0f} s) cannot be aligned"
        if why is not None:
            excluded.append(ExcludedClip(c.id, c.source_file, why, m.as_dict(full=True)))
            continue
        trial_group[c.id] = actions[0].content if actions else "other"  # every part's split is the trial's
        if len(actions) == 1 and not kit:
            parts = clip_parts(c.motion.positions, fps, config.max_clip_seconds)
        else:
            parts = [c.motion.positions]
        for i, p in enumerate(parts):
            part_id, part_actions = c.id if len(parts) == 1 else f"{c.id}_part{i + 1}", actions
            if len(parts) > 1:  # a part of a long trial is labelled by its own motion (a walk's part may turn back)
                pm = measure(p, fps)
                fitting, bad = _fitting_label(actions[0], described or actions[0], pm, config.min_seconds)
                if fitting is None:
                    why = f"{desc!r}, this part: {bad}"
                    excluded.append(ExcludedClip(part_id, c.source_file, why, pm.as_dict(full=True)))
                    continue
                part_actions = [fitting]
            kept.append(_Kept(c, part_id, p, part_actions, kit))
    if not kept:
        raise ValueError(f"build_corpus (cmu): every one of the {len(clips)} trials was excluded")

    # Splits by trial: KITML_TEST_SHARE of the KIT-ML trials -> test_kitml; the rest 0.6/0.2/0.2 per content.
    split_of: dict[str, str] = {}
    kit_trials = sorted({k.clip.id for k in kept if k.kit})
    order = np.random.default_rng([int(seed) & 0xFFFFFFFF, 77]).permutation(len(kit_trials))
    for i in order[: int(round(KITML_TEST_SHARE * len(kit_trials)))]:
        split_of[kit_trials[i]] = "test_kitml"
    groups: dict[str, set[str]] = defaultdict(set)
    for trial, group in trial_group.items():
        if trial not in split_of:
            groups[group].add(trial)
    for key in sorted(groups):
        group_seed = (int(seed) * 1_000_003 + stable_hash("cmu/" + key)) & 0xFFFFFFFF
        split_of.update(assign_splits(sorted(groups[key]), group_seed, config.ratios, SPLIT_NAMES))

    items: list[CorpusItem] = []
    for k in kept:
        split = split_of[k.clip.id]
        rng = np.random.default_rng([int(seed) & 0xFFFFFFFF, 78, stable_hash(k.id)])
        if k.kit:
            sents, tests = list(k.kit), (list(k.kit) if split != "train" else [])
        else:
            one = k.actions[0].content if len(k.actions) == 1 else ""
            m = measure(k.positions, fps) if one in sentences.VERB_PHRASES else None
            n, nt = config.phrasings_per_clip, config.test_phrasings_per_clip
            if m is not None:
                sents = _single_bandai_sentences(one, m, "train", n, rng)
                tests = _single_bandai_sentences(one, m, "test", nt, rng) if split != "train" else []
            else:
                sents = description_sentences(k.actions, "train", n, rng)
                tests = description_sentences(k.actions, "test", nt, rng) if split != "train" else []
            if config.extra_phrasings:  # their own stream: the draws above are those of a corpus without them
                more = np.random.default_rng([int(seed) & 0xFFFFFFFF, 79, stable_hash(k.id)])
                ne = config.extra_phrasings
                extra = (_single_bandai_sentences(one, m, sentences.EXTRA, ne, more) if m is not None
                         else description_sentences(k.actions, sentences.EXTRA, ne, more))  # fmt: skip
                sents += [x for x in extra if x not in sents]
        labels = {kk: v for kk, v in k.clip.labels.items() if kk != "kitml"}
        labels["content"] = k.content
        items.append(
            CorpusItem(
                id=k.id,
                positions=k.positions,
                sentences=sents,
                test_sentences=tests,
                labels=labels,
                split=split,
                kind="single",
                synthesised=False,
                segments=[{"start": 0, "end": len(k.positions), "sentence": sents[0], "source_id": k.id}],
                source_ids=[k.id],
                source_file=k.clip.source_file,
            )
        )
    split_ids: dict[str, list[str]] = defaultdict(list)
    for tid, s in sorted(split_of.items()):
        split_ids[s].append(tid)
    return Corpus(items=items, excluded=excluded, seed=seed, fps=fps, split_ids=dict(split_ids), novel_pairs={})
