"""Multi-action prompts: split a sentence into action clauses and plan how to generate them.

A plan is a list of sequential segments; a segment is either one clause for the whole body, or a superimposed
pair: one clause drives the upper-body stream, the other the lower-body stream. This inference-time composition
is kinetext's, not the paper's (the paper trains and generates from whole sentences; it has no clause splitting):
it uses the paper's two-stream decoder (Section 3), whose upper- and lower-body streams each take their own code.
The streams are not independent: the trunk output (root height and the trajectory channels) reads all four limb
branches, so in "A while B" the arm clause also steers the path (measured in docs/generation.md).

Rules (in this order; matching is case-insensitive, the words themselves are kept):
1. Sentences (". ", ";") and sequential connectors split in order: "then", "and then", ", then", "after that",
   "and after that", "afterwards", ", next", "and finally", ", and finally", "finally", "lastly", "and lastly";
   a leading "first" is dropped.
2. Inside a piece, time words fix the order, not the word order: "A before B" plays [A, B] and "before B, A"
   reorders to [A, B]; "A after B" reorders to [B, A] and "after B, A" plays [B, A]. ("after that" is rule 1.)
3. Inside a clause, "A while B", "while B, A", "A and simultaneously B", "A and B at the same time", "A, B-ing
   along the way" become a superimposed pair when one side is an upper-body action (hands, arms: wave, raise,
   punch, ...) and the other a lower-body one (walk, run, kick, ...); the upper clause drives the arms, the lower
   the legs. Otherwise (e.g. "turns left while walking", both legs) the clause is kept whole.
4. Each clause gets the sentence's subject when it has none ("a person walks, then waves" -> "a person waves";
   "a person" when the prompt names nobody); a clause that starts with a gerund becomes "SUBJECT is VERB-ing ..."
   ("while waving" -> "a person is waving"). A prompt with nothing to split is kept exactly as written.
Rule-based because the prompts are short, templated English (the corpus's own connectors); no parser is needed.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

SEQUENTIAL = re.compile(
    r"\s*(?:[.;]\s+|[.;]$)"  # sentence boundaries
    r"|\s*,?\s*\band\s+(?:then|finally|lastly|after\s+that)\b\s*,?\s*"
    r"|\s*,?\s*\b(?:then|after\s+that|afterwards|finally|lastly)\b\s*,?\s*"
    r"|\s*,\s*next\b\s*,?\s*",
    re.IGNORECASE,
)
LEADING_FIRST = re.compile(r"^\s*(?:first(?:ly)?|at\s+first)\b\s*,?\s*", re.IGNORECASE)
_SUBJECT = (
    r"(?:(?:a|an|the|this|that|one)\s+(?:\w+\s+)?(?:person|man|woman|character|human|figure|boy|girl|guy|lady|"
    r"actor|dancer|child|kid|individual|people|someone|player|athlete)|someone|somebody|he|she|they|it|i|you|we)\b"
)
SUBJECT = re.compile("^" + _SUBJECT, re.IGNORECASE)
SUBJECT_ANYWHERE = re.compile(r"\b" + _SUBJECT, re.IGNORECASE)
DEFAULT_SUBJECT = "a person"  # for split clauses when the prompt names nobody ("walks, then waves")
UPPER_STEMS = (
    "wav", "rais", "hand", "arm", "punch", "bye", "goodbye", "beckon", "call", "guid", "point", "gestur", "slash",
    "clap", "salut", "greet", "respond", "nod", "lift", "throw", "box", "scratch", "drink", "phone", "signal",
)  # fmt: skip
LOWER_STEMS = (
    "walk", "run", "jog", "dash", "sprint", "step", "stroll", "march", "kick", "jump", "hop", "skip", "strid",
    "pac", "rac", "rush", "bolt", "charg", "ambl", "wander", "retreat", "proceed", "turn", "curv", "veer", "squat",
    "foot", "feet", "leg", "circle", "forward", "backward",
)  # fmt: skip


@dataclass(frozen=True)
class Segment:
    """One sequential part of a plan. `upper == lower` for a whole-body clause; otherwise a superimposed pair."""

    upper: str
    lower: str

    @property
    def superimposed(self) -> bool:
        return self.upper != self.lower

    @property
    def text(self) -> str:
        return self.upper if not self.superimposed else f"{self.lower} while {_strip_subject(self.upper)}"


@dataclass(frozen=True)
class ClausePlan:
    sentence: str
    segments: tuple[Segment, ...]

    @property
    def is_single(self) -> bool:
        return len(self.segments) == 1 and not self.segments[0].superimposed

    def texts(self) -> list[str]:
        """The distinct clause sentences the model has to generate, in first-use order."""
        out: list[str] = []
        for s in self.segments:
            for t in (s.lower, s.upper):
                if t not in out:
                    out.append(t)
        return out


def _clean(s: str) -> str:
    s = re.sub(r"\s+", " ", s).strip(" ,.;")
    return s


def _strip_subject(s: str) -> str:
    m = SUBJECT.match(s)
    rest = s[m.end() :].strip() if m else s
    return re.sub(r"^is\s+", "", rest, flags=re.IGNORECASE)


def _body_part(clause: str) -> str:
    """'upper', 'lower' or '' (both or neither) from the action words of a clause."""
    words = re.findall(r"[a-z]+", clause.lower())
    up = any(w.startswith(UPPER_STEMS) for w in words)
    low = any(w.startswith(LOWER_STEMS) for w in words)
    return "upper" if up and not low else "lower" if low and not up else ""


def _order(piece: str) -> list[str]:
    """Rule 2: 'before' keeps the order, 'after' reverses it."""
    m = re.match(r"^(before|after)\s+(.+?),\s*(.+)$", piece, re.IGNORECASE)
    if m:
        first, second = (m.group(3), m.group(2)) if m.group(1).lower() == "before" else (m.group(2), m.group(3))
        return [*_order(first), *_order(second)]
    m = re.search(r"\s*,?\s*\b(before|after)\s+", piece, re.IGNORECASE)
    if m and m.start() > 0:
        a, b = piece[: m.start()], piece[m.end() :]
        if m.group(1).lower() == "after":
            a, b = b, a
        return [*_order(a), *_order(b)]
    return [piece]


SIMULTANEOUS = (
    re.compile(r"^while\s+(?P<b>.+?),\s*(?P<a>.+)$", re.IGNORECASE),
    re.compile(r"^(?P<a>.+?)\s*,?\s+while\s+(?P<b>.+)$", re.IGNORECASE),
    re.compile(r"^(?P<a>.+?)\s*,?\s+and\s+simultaneously\s+(?P<b>.+)$", re.IGNORECASE),
    re.compile(r"^(?P<a>.+?)\s+and\s+(?P<b>.+?)\s+at\s+the\s+same\s+time$", re.IGNORECASE),
    re.compile(r"^(?P<a>.+?),\s*(?P<b>\w+ing\b.*?)\s+along\s+the\s+way$", re.IGNORECASE),
)


def _simultaneous(clause: str) -> tuple[str, str] | None:
    """Rule 3: (main, concurrent) when the clause names two actions at once, else None."""
    for pattern in SIMULTANEOUS:
        m = pattern.match(clause)
        if m:
            return _clean(m.group("a")), _clean(m.group("b"))
    return None


def _with_subject(clause: str, subject: str) -> str:
    clause = _clean(clause)
    if not subject or SUBJECT.match(clause):
        return clause
    first = clause.split(" ", 1)[0].lower()
    if first.endswith("ing") and len(first) > 4:
        return f"{subject} is {clause}"
    return f"{subject} {clause}"


def split_clauses(sentence: str) -> ClausePlan:
    """Split a prompt into sequential segments (whole-body clauses or superimposed upper/lower pairs)."""
    if not isinstance(sentence, str) or not sentence.strip():
        raise ValueError(f"prompt must be a non-empty sentence, got {sentence!r}")
    text = _clean(sentence)
    text = LEADING_FIRST.sub("", text)
    pieces = [p for p in (_clean(LEADING_FIRST.sub("", x)) for x in SEQUENTIAL.split(text)) if p]
    ordered = [_clean(c) for p in pieces for c in _order(p) if _clean(c)]
    starts = [m.group(0) for m in map(SUBJECT.match, ordered) if m]
    anywhere = SUBJECT_ANYWHERE.search(text)
    subject = starts[0] if starts else anywhere.group(0) if anywhere else DEFAULT_SUBJECT
    segments: list[Segment] = []
    for c in ordered:
        pair = _simultaneous(c)
        if pair is not None:
            a, b = pair
            m = SUBJECT.match(b)
            if m and not SUBJECT.match(a):  # "while B, A" puts the subject in B
                a = f"{m.group(0)} {a}"
            pa, pb = _body_part(a), _body_part(b)
            if {pa, pb} == {"upper", "lower"}:
                sa, sb = _with_subject(a, subject), _with_subject(b, subject)
                upper, lower = (sa, sb) if pa == "upper" else (sb, sa)
                segments.append(Segment(upper=upper, lower=lower))
                continue
        whole = _with_subject(c, subject)
        segments.append(Segment(upper=whole, lower=whole))
    if not segments:
        raise ValueError(f"prompt has no action clause: {sentence!r}")
    if len(segments) == 1 and not segments[0].superimposed:
        segments = [Segment(upper=text, lower=text)]  # nothing to split: the prompt as written
    return ClausePlan(sentence=sentence, segments=tuple(segments))
