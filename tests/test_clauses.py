"""Clause splitting on a table of prompts: sequential order, reordering words, superimposed upper/lower pairs."""

from __future__ import annotations

import pytest

from kinetext.generation.clauses import ClausePlan, Segment, split_clauses


def W(text: str) -> Segment:  # noqa: N802 - a whole-body segment
    return Segment(upper=text, lower=text)


def S(upper: str, lower: str) -> Segment:  # noqa: N802 - a superimposed pair
    return Segment(upper=upper, lower=lower)


TABLE = [
    ("a person walks forward", [W("a person walks forward")]),
    ("a person walks forward, then waves", [W("a person walks forward"), W("a person waves")]),
    ("a man jumps and then kicks", [W("a man jumps"), W("a man kicks")]),
    ("someone runs, after that bows", [W("someone runs"), W("someone bows")]),
    (
        "someone kicks, then jumps, and finally bows",
        [W("someone kicks"), W("someone jumps"), W("someone bows")],
    ),
    (
        "first a woman waves with both hands, then walks backward, and then runs",
        [W("a woman waves with both hands"), W("a woman walks backward"), W("a woman runs")],
    ),
    ("a person walks, next runs, and lastly bows", [W("a person walks"), W("a person runs"), W("a person bows")]),
    ("a person jumps before walking away", [W("a person jumps"), W("a person is walking away")]),
    ("before running forward, a woman bows", [W("a woman bows"), W("a woman is running forward")]),
    ("a person sits down after walking in a circle", [W("a person is walking in a circle"), W("a person sits down")]),
    ("after waving, someone runs", [W("someone is waving"), W("someone runs")]),
    ("a person walks forward while waving both hands", [S("a person is waving both hands", "a person walks forward")]),
    ("a person waves while walking forward", [S("a person waves", "a person is walking forward")]),
    (
        "while running forward, a character raises the right hand",
        [S("a character raises the right hand", "a character is running forward")],
    ),
    ("a man walks and waves both hands at the same time", [S("a man waves both hands", "a man walks")]),
    ("a person runs and simultaneously raises both hands", [S("a person raises both hands", "a person runs")]),
    ("a figure walks forward, waving a hand along the way", [S("a figure is waving a hand", "a figure walks forward")]),
    ("a person turns left while walking", [W("a person turns left while walking")]),  # both on the legs: kept
    ("a person walks and turns right", [W("a person walks and turns right")]),  # plain "and" is one action
    (
        "A person walks. Then he kicks with the left leg; finally he dances.",
        [W("A person walks"), W("he kicks with the left leg"), W("he dances")],
    ),
    ("walks forward, then waves", [W("a person walks forward"), W("a person waves")]),
    (
        "a person waves while walking, then runs forward",
        [S("a person waves", "a person is walking"), W("a person runs forward")],
    ),
    ("dances happily", [W("dances happily")]),
]


@pytest.mark.parametrize(("sentence", "segments"), TABLE, ids=[t[0][:40] for t in TABLE])
def test_split_table(sentence, segments):
    plan = split_clauses(sentence)
    assert isinstance(plan, ClausePlan)
    assert list(plan.segments) == segments


def test_plan_properties():
    single = split_clauses("a person walks")
    assert single.is_single and single.texts() == ["a person walks"]
    plan = split_clauses("a person walks while waving, then walks")
    assert not plan.is_single
    assert plan.segments[0].superimposed and not plan.segments[1].superimposed
    assert plan.texts() == ["a person walks", "a person is waving"]  # the repeated clause is generated once per text
    assert plan.segments[0].text == "a person walks while waving"


@pytest.mark.parametrize("bad", ["", "   ", None, ", then ."])
def test_bad_prompts(bad):
    with pytest.raises(ValueError, match="prompt"):
        split_clauses(bad)
