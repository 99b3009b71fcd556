"""From a content label and a clip's measurement to what the sentences may say, or why the clip is excluded.

The content labels are read from tables/labels.json; the thresholds are read off the measured distributions of all
3,076 Bandai-Namco clips (docs/data-card.md).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

from kinetext.data.corpus import tables
from kinetext.data.corpus.measure import ClipMeasurement
from kinetext.data.corpus.tables import TEXT, tuple_of

_LABEL_LISTS = ("LOCOMOTION", "HAND_ACTIONS", "OTHER_ACTIONS", "CMU_CONTENTS", "RULED_CMU_CONTENTS")
_LABELS = tables.load("labels", {k: tuple_of(TEXT) for k in _LABEL_LISTS})
LOCOMOTION: tuple[str, ...] = _LABELS["LOCOMOTION"]
HAND_ACTIONS: tuple[str, ...] = _LABELS["HAND_ACTIONS"]
OTHER_ACTIONS: tuple[str, ...] = _LABELS["OTHER_ACTIONS"]
KNOWN_CONTENTS = LOCOMOTION + HAND_ACTIONS + OTHER_ACTIONS
# Contents that only the CMU corpus uses (kinetext.data.corpus.cmu); judged by `vertical_contradiction` and the
# direction rules below. Bandai's contents keep their rules unchanged.
CMU_CONTENTS: tuple[str, ...] = _LABELS["CMU_CONTENTS"]
RULED_CMU_CONTENTS: tuple[str, ...] = _LABELS["RULED_CMU_CONTENTS"]  # those `cmu_contradiction` judges
ALL_CONTENTS = KNOWN_CONTENTS + CMU_CONTENTS
# Hand actions whose upper body can be put onto a locomotion clip (the two streams of the paper).
SUPERIMPOSABLE_HANDS = HAND_ACTIONS[:6]

# Thresholds (mm, degrees, seconds).
MIN_TRAVEL_MM = 1000.0  # a locomotion clip must get at least this far
MAX_STANDING_MM = 500.0  # an action performed on the spot must not drift further
IN_PLACE_MM = 300.0  # below this net displacement a sentence may say "on the spot"
STRAIGHT_DEG = 12.0  # |travel direction| below this is straight ahead
SIDEWAYS_DEG = (70.0, 110.0)  # |travel direction| in this band is a sidestep
BACKWARD_DEG = 150.0  # |travel direction| above this is straight back
TURN_DEG = 45.0  # a heading change beyond this is a turn
TURN_AROUND_DEG = 135.0  # ... and beyond this the character ends facing back
MIN_HAND_PATH_MM = 500.0  # a hand that gestures moves at least this far relative to the chest
ONE_HAND_RATIO = 2.0  # a one-hand action: the labelled hand moves at least this many times the other
BOTH_HANDS_RATIO = 0.5  # a two-hand action: the lesser hand moves at least this share of the other
MIN_RAISE_MM = -100.0  # a raised hand gets at least this high relative to its shoulder
MIN_BOW_MM = 50.0  # a bow lowers the head towards the pelvis by at least this
MIN_POSE_MOTION_MM = 50.0  # below this mean joint path the clip is a frozen pose
# CMU actions (read off the CMU trials' measurements, docs/data-card.md "Fidelity rules").
MIN_JUMP_RISE_MM = 50.0  # a jump lifts the root this far above its standing height
MIN_SIT_DROP_MM = 250.0  # sitting: the root stays this far below its standing height for >= HOLD_S
MIN_SQUAT_DROP_MM = 200.0  # squatting: likewise
MIN_STAIRS_MM = 150.0  # stairs: the root ends at least this much higher (up) or lower (down) than it starts
MIN_SIDESTEP_MM = 400.0  # a sidestep's sideways path (steps in each frame's facing) is at least this long ...
SIDESTEP_RATIO = 1.0  # ... and at least this many times its forward plus backward path
MIN_KICK_LIFT_MM = 300.0  # a kick lifts an ankle at least this high above the floor (Bandai's kick: 1025 mm)


@dataclass(frozen=True)
class Direction:
    """Measured direction words of a clip: travel ("forward", "backward", "left", "right", "forward-left", ...,
    or "" when on the spot), turn ("left"/"right"/"" ) and whether the turn ends facing back."""

    travel: str
    turn: str
    turn_around: bool
    in_place: bool


class Travel(Protocol):
    """What `travel_direction` reads: the corpus's `ClipMeasurement` and the judge's `Measures` both have it."""

    net_mm: float
    travel_heading_deg: float


class Hands(Protocol):
    """What `moving_hand` reads: the corpus's `ClipMeasurement` and the judge's `Measures` both have it."""

    left_hand_mm: float
    right_hand_mm: float


def travel_direction(m: Travel) -> str:
    """ "forward", "backward", "left", "right", "forward-left", ... by the net displacement's direction relative to
    the start facing, or "" below MIN_TRAVEL_MM."""
    if m.net_mm < MIN_TRAVEL_MM:
        return ""
    a = m.travel_heading_deg
    side = "left" if a > 0 else "right"
    if abs(a) < STRAIGHT_DEG:
        return "forward"
    if abs(a) > BACKWARD_DEG:
        return "backward"
    if SIDEWAYS_DEG[0] <= abs(a) <= SIDEWAYS_DEG[1]:
        return side
    return ("forward-" if abs(a) < SIDEWAYS_DEG[0] else "backward-") + side


def direction_of(m: ClipMeasurement) -> Direction:
    turn = ""
    if abs(m.heading_change_deg) >= TURN_DEG:
        turn = "left" if m.heading_change_deg > 0 else "right"
    return Direction(
        travel=travel_direction(m),
        turn=turn,
        turn_around=abs(m.heading_change_deg) >= TURN_AROUND_DEG,
        in_place=m.net_mm < IN_PLACE_MM,
    )


def moving_hand(m: Hands) -> str:
    """Which hand gestures: "left", "right", "both" or "" (neither moves enough)."""
    lo, hi = sorted((m.left_hand_mm, m.right_hand_mm))
    if hi < MIN_HAND_PATH_MM:
        return ""
    if lo >= BOTH_HANDS_RATIO * hi and lo >= MIN_HAND_PATH_MM:
        return "both"
    if hi >= ONE_HAND_RATIO * max(lo, 1e-6):
        return "left" if m.left_hand_mm > m.right_hand_mm else "right"
    return ""


def has_rule(content: str) -> bool:
    """Whether `contradiction` judges this content (Bandai's contents and RULED_CMU_CONTENTS); for the other
    CMU contents ("other", "dance", "climb", ...) it only checks the length."""
    return content in KNOWN_CONTENTS or content in RULED_CMU_CONTENTS


def cmu_contradiction(content: str, m: ClipMeasurement) -> str | None:
    """The rules of the CMU-only contents (RULED_CMU_CONTENTS); None for the others (no rule: not judged)."""
    if content == "jump":
        if m.root_rise_mm < MIN_JUMP_RISE_MM:
            return f"jump: the root rises only {m.root_rise_mm:.0f} mm above standing (< {MIN_JUMP_RISE_MM:.0f})"
    elif content in ("sit", "squat"):
        need = MIN_SIT_DROP_MM if content == "sit" else MIN_SQUAT_DROP_MM
        if m.root_drop_mm < need:
            return f"{content}: the root stays at most {m.root_drop_mm:.0f} mm below standing height (< {need:.0f})"
    elif content in ("walk-up-stairs", "walk-down-stairs"):
        sign = 1.0 if content == "walk-up-stairs" else -1.0
        if sign * m.vertical_travel_mm < MIN_STAIRS_MM:
            need = sign * MIN_STAIRS_MM
            return f"{content}: the root ends {m.vertical_travel_mm:+.0f} mm from where it starts (needs {need:+.0f})"
    elif content == "sidestep":
        along = m.forward_path_mm + m.backward_path_mm
        if m.lateral_path_mm < MIN_SIDESTEP_MM or m.lateral_path_mm < SIDESTEP_RATIO * along:
            return f"sidestep: {m.lateral_path_mm:.0f} mm sideways against {along:.0f} mm forward and back"
    elif content == "turn" and m.max_abs_heading_deg < TURN_DEG:
        return f"turn: the facing changes at most {m.max_abs_heading_deg:.0f} deg (< {TURN_DEG:.0f})"
    return None


def contradiction(content: str, m: ClipMeasurement, min_seconds: float) -> str | None:
    """Why a clip's motion contradicts its content label (a one-line reason with the measured number), or None.

    Bandai's contents (KNOWN_CONTENTS) have the rules below; the CMU-only contents (CMU_CONTENTS) have
    `cmu_contradiction` (no rule, None, for those outside RULED_CMU_CONTENTS); anything else is unknown."""
    if content in CMU_CONTENTS:
        if m.seconds < min_seconds:
            return f"too short: {m.seconds:.2f} s < {min_seconds} s"
        return cmu_contradiction(content, m)
    if content not in KNOWN_CONTENTS:
        return f"unknown content label {content!r}"
    if m.seconds < min_seconds:
        return f"too short: {m.seconds:.2f} s < {min_seconds} s"
    if m.pose_motion_mm < MIN_POSE_MOTION_MM:
        return f"static: mean joint path {m.pose_motion_mm:.0f} mm < {MIN_POSE_MOTION_MM:.0f} mm"
    d = direction_of(m)
    if content in LOCOMOTION:
        if m.net_mm < MIN_TRAVEL_MM:
            return f"{content} barely travels: net displacement {m.net_mm:.0f} mm < {MIN_TRAVEL_MM:.0f} mm"
        if content.startswith("walk-turn-"):
            want = content.rsplit("-", 1)[1]
            if d.turn != want:
                return f"{content} turns {m.heading_change_deg:+.0f} deg (positive = left), needs a {want} turn"
            return None
        want_travel = {
            "walk-back": "backward",
            "walk-left": "forward-left",
            "walk-right": "forward-right",
        }.get(content, "forward")
        if d.travel != want_travel:
            return f"{content} travels at {m.travel_heading_deg:+.0f} deg ({d.travel or 'nowhere'}), not {want_travel}"
        if d.turn:
            return f"{content} turns {m.heading_change_deg:+.0f} deg while its label has no turn"
        return None
    if content != "dance-short" and content != "dance-long" and m.net_mm > MAX_STANDING_MM:
        return f"{content} should be on the spot but travels {m.net_mm:.0f} mm"
    if content in HAND_ACTIONS:
        hand = moving_hand(m)
        hands = f"left hand {m.left_hand_mm:.0f} mm, right hand {m.right_hand_mm:.0f} mm"
        if not hand:
            return f"{content}: no clear gesturing hand ({hands})"
        for want in ("both", "left", "right"):
            if f"-{want}-hand" in content and hand != want:
                return f"{content}: the moving hand is {hand} ({hands})"
        if content.startswith("raise-up-"):
            raises = {"left": [m.left_hand_raise_mm], "right": [m.right_hand_raise_mm]}
            raises["both"] = raises["left"] + raises["right"]
            if min(raises[hand]) < MIN_RAISE_MM:
                return f"{content}: hand stays {-min(raises[hand]):.0f} mm below the shoulder"
        return None
    if content == "bow" and m.head_lowering_mm < MIN_BOW_MM:
        return f"bow: the head drops only {m.head_lowering_mm:.0f} mm"
    if content == "kick" and m.foot_lift_mm < MIN_KICK_LIFT_MM:
        return f"kick: no ankle gets higher than {m.foot_lift_mm:.0f} mm (< {MIN_KICK_LIFT_MM:.0f})"
    return None
