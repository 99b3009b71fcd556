"""The judge: does a motion do what an action label says, and not what its neighbours do? (kinetext's, not the paper's)

One rule per action label of the corpora. Each names what makes the action *that* action: a walk and a run differ in
speed, a raise and a wave in whether the wrist oscillates, a jump needs both feet off the floor, a sit needs the root
low while the feet stay on the floor (taken from where they rest, so sinking through it does not pass), and every
rule needs the body itself to move (a statue, sliding, turning or sinking, fails). The thresholds were read off the
captured clips of the training and validation splits of the Bandai-Namco + CMU store (docs/evaluation.md "The
judge"), never off test clips. Labels whose captured clips no measure here separates from others (punch, slash,
dance, bye, call, ...) are "not judged" with the reason in `NOT_JUDGED`; `kinetext judge --list` prints both tables.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

# the corpus's direction words (>= 1 m; 12 / 70-110 / 150 deg) and gesturing hand (path >= 500 mm, 2x / half the other)
from kinetext.data.corpus.rules import moving_hand, travel_direction
from kinetext.evaluation.judge_measures import Measures, measure

# Thresholds (mm, mm/s, degrees, seconds); the captured figures beside each are train-split percentiles.
MIN_BODY_MOTION_MM = 100.0  # a joint's smoothed path spans at least this (captured: >= 171 for every action)
MIN_TRAVEL_MM = 1000.0  # locomotion gets at least this far
MIN_STEPS = 2  # locomotion lands a foot at least this often (a glide lands none)
MAX_STANDING_MM = 500.0  # an action on the spot drifts at most this far
MIN_MOVING_SHARE = 0.5  # locomotion travels faster than 0.4 m/s over at least this share of its 1 s windows
WALK_SPEED_MM_S = (300.0, 1800.0)  # walks: median speed in this band (captured walks: 2nd-98th pct 350-1640)
RUN_SPEED_MM_S = 1800.0  # runs: median speed at least this (captured runs: 80 % above 2.5 m/s) ...
JOG_SPEED_MM_S = 1200.0  # ... or at least this with flight phases on >= RUN_FLIGHT of the moving frames
RUN_FLIGHT = 0.1  # (captured walks: 98 % have none)
DASH_SPEED_MM_S = 2500.0  # a dash: median speed at least this (captured dashes: 2.5-4.3 m/s)
MAX_WALK_FLIGHT = 0.15  # a walk keeps a foot on the floor
TURN_DEG = 45.0  # a heading change beyond this is a turn
MIN_TURN_DEG = 60.0  # an on-the-spot turn reaches at least this (captured CMU turns: 5th pct 55, median 102)
MIN_ABOVE_HEAD_S = 0.4  # a raise holds the wrist above the head joint at least this long (captured raises: median 1.3)
MAX_RAISE_REVERSALS = 2  # ... and does not swing it side to side (captured raises: <= 1)
MIN_WAVE_REVERSALS = 3  # a wave swings the wrist side to side at least this often above the chest (median 8-10)
MIN_WAVE_UP_S = 0.5  # ... with the wrist above the chest at least this long
MIN_BOW_DROP_MM = 60.0  # a bow lowers the head towards the pelvis (captured: 5th pct 63) ...
MIN_BOW_LEAN_MM = 150.0  # ... and leans it forward (captured: 5th pct 188)
MAX_BOW_ROOT_DROP_MM = 200.0  # ... without the hips going down (a squat or a sit)
MIN_JUMP_AIR_S = 0.16  # a jump has both feet off the floor for two frames at 12.5 Hz (captured: 5th pct 0.24 s) ...
MIN_JUMP_RISE_MM = 80.0  # ... with the root that much above standing (captured jumps: 2nd pct 100; runs: 98th pct 72)
MAX_JUMP_AIR_SPEED_MM_S = 2400.0  # ... nor a stride (airborne ground speed: jumps' 95th pct 2.2 m/s, runs' 20th 2.4)
MIN_SIT_DROP_MM = 250.0  # sitting: the root held this far below standing for 0.5 s (captured sits: >= 361)
MIN_SQUAT_DROP_MM = 200.0
MAX_LOW_FEET_MM = 80.0  # ... while the lowest foot stays this close to the floor (captured sits: <= 54)
MAX_SINK_MM = 100.0  # no foot ever gets this far below the floor
MIN_KICK_MM = 50.0  # a kick lifts an ankle above the other leg's knee, forward of the root (captured walks: <= -135)
MAX_KICK_TRAVEL_MM = 1000.0  # ... without travelling like a stride (captured kicks: <= 307 mm)
MIN_STAIRS_MM = 150.0
MIN_SIDESTEP_MM = 400.0
SIDESTEP_RATIO = 1.0


@dataclass(frozen=True)
class Rule:
    action: str
    checks: str  # what it checks, in words (`kinetext judge --list`)
    fn: Callable[[Measures, bool], str | None]  # (measures, upper stream) -> why it fails, or None


@dataclass(frozen=True)
class Verdict:
    action: str
    passed: bool
    reason: str  # why it failed ("" when it passed)
    measures: Measures

    def as_dict(self) -> dict:
        d = {"action": self.action, "passed": self.passed, "reason": self.reason}
        return {**d, "measures": self.measures.as_dict()}


def _moving(m: Measures) -> str | None:
    if m.body_motion_mm < MIN_BODY_MOTION_MM:
        return f"static: no joint's smoothed path spans over {m.body_motion_mm:.0f} mm (< {MIN_BODY_MOTION_MM:.0f})"
    return None


def _locomotion(m: Measures) -> str | None:
    if m.net_mm < MIN_TRAVEL_MM:
        return f"barely travels: net displacement {m.net_mm:.0f} mm < {MIN_TRAVEL_MM:.0f} mm"
    if m.steps < MIN_STEPS:
        return f"no steps: a foot lands {m.steps} times (< {MIN_STEPS}): the body glides"
    if m.moving_share < MIN_MOVING_SHARE:
        return f"travels on only {m.moving_share:.0%} of the clip (< {MIN_MOVING_SHARE:.0%})"
    return None


def _walk_pace(m: Measures) -> str | None:
    lo, hi = WALK_SPEED_MM_S
    if not lo <= m.median_speed_mm_s <= hi:
        return f"not walking pace: median speed {m.median_speed_mm_s / 1000:.2f} m/s outside {lo / 1000}-{hi / 1000}"
    if m.flight_share > MAX_WALK_FLIGHT:
        return f"both feet off the floor on {m.flight_share:.0%} of moving frames: a run, not a walk"
    return None


def _run_pace(m: Measures) -> str | None:
    s = m.median_speed_mm_s
    if s >= RUN_SPEED_MM_S or (s >= JOG_SPEED_MM_S and m.flight_share >= RUN_FLIGHT):
        return None
    return (f"not running: median speed {s / 1000:.2f} m/s (< {RUN_SPEED_MM_S / 1000}), flight on "
            f"{m.flight_share:.0%} of moving frames")  # fmt: skip


def _no_turn(m: Measures) -> str | None:
    if abs(m.heading_change_deg) >= TURN_DEG:
        return f"turns {m.heading_change_deg:+.0f} deg while the label has no turn"
    return None


def _first(*checks: str | None) -> str | None:
    return next((c for c in checks if c), None)


def _travels(want: str) -> Callable[[Measures], str | None]:
    def check(m: Measures) -> str | None:
        d = travel_direction(m)
        if d != want:
            return f"travels at {m.travel_heading_deg:+.0f} deg ({d or 'nowhere'}), not {want}"
        return None

    return check


def _walk_rule(direction: str) -> Callable[[Measures, bool], str | None]:
    return lambda m, _: _first(_locomotion(m), _travels(direction)(m), _no_turn(m), _walk_pace(m))


def _walk_turn(side: str) -> Callable[[Measures, bool], str | None]:
    def rule(m: Measures, _: bool) -> str | None:
        change = m.heading_change_deg
        if (change >= TURN_DEG) != (side == "left") or abs(change) < TURN_DEG:
            return _first(_locomotion(m), f"turns {change:+.0f} deg (positive = left), needs a {side} turn of "
                          f">= {TURN_DEG:.0f}")  # fmt: skip
        return _first(_locomotion(m), _walk_pace(m))

    return rule


def _on_spot(m: Measures, upper: bool) -> str | None:
    if not upper and m.net_mm > MAX_STANDING_MM:
        return f"should be on the spot but travels {m.net_mm:.0f} mm"
    return None


def _hands(side: str, m: Measures) -> str | None:
    hand = moving_hand(m)
    if side and hand != side:
        return (f"the gesturing hand is {hand or 'neither'} (left wrist path {m.left_hand_mm:.0f} mm, right "
                f"{m.right_hand_mm:.0f} mm), needs {side}")  # fmt: skip
    return None


def _sides(side: str) -> tuple[str, ...]:
    return ("left", "right") if side == "both" else (side,)


def _raise(side: str) -> Callable[[Measures, bool], str | None]:
    def rule(m: Measures, upper: bool) -> str | None:
        bad = _first(_on_spot(m, upper), _hands(side, m))
        if bad:
            return bad
        for s in _sides(side):
            held, rev = getattr(m, f"{s}_above_head_s"), getattr(m, f"{s}_reversals")
            if held < MIN_ABOVE_HEAD_S:
                return f"the {s} wrist is above the head for {held:.2f} s (< {MIN_ABOVE_HEAD_S}): not raised"
            if rev > MAX_RAISE_REVERSALS:
                return f"the {s} wrist swings side to side {rev} times: a wave, not a raise"
        return None

    return rule


def _wave(side: str) -> Callable[[Measures, bool], str | None]:
    def rule(m: Measures, upper: bool) -> str | None:
        bad = _first(_on_spot(m, upper), _hands(side, m) if side else None)
        if bad:
            return bad
        sides = _sides(side) if side else ("left", "right")
        fails = []
        for s in sides:
            up, rev = getattr(m, f"{s}_above_chest_s"), getattr(m, f"{s}_reversals")
            if up < MIN_WAVE_UP_S or rev < MIN_WAVE_REVERSALS:
                fails.append(f"the {s} wrist swings {rev} times (< {MIN_WAVE_REVERSALS}) with {up:.2f} s above the "
                             f"chest (needs {MIN_WAVE_UP_S})")  # fmt: skip
        if side:  # every named hand waves
            return fails[0] if fails else None
        return fails[0] if len(fails) == 2 else None  # "waves": either hand

    return rule


def _bow(m: Measures, upper: bool) -> str | None:
    if m.head_drop_mm < MIN_BOW_DROP_MM or m.head_forward_mm < MIN_BOW_LEAN_MM:
        return (f"bow: the head drops {m.head_drop_mm:.0f} mm (needs {MIN_BOW_DROP_MM:.0f}) and leans "
                f"{m.head_forward_mm:.0f} mm forward (needs {MIN_BOW_LEAN_MM:.0f})")  # fmt: skip
    if m.airborne_s >= MIN_JUMP_AIR_S:
        return f"bow: both feet leave the floor for {m.airborne_s:.2f} s: a jump's crouch, not a bow"
    if m.root_drop_mm > MAX_BOW_ROOT_DROP_MM:
        return f"bow: the hips go down {m.root_drop_mm:.0f} mm (> {MAX_BOW_ROOT_DROP_MM:.0f}): a squat or a sit"
    return _on_spot(m, upper)


def _jump(m: Measures, _: bool) -> str | None:
    if m.air_speed_mm_s > MAX_JUMP_AIR_SPEED_MM_S:
        return f"jump: airborne at {m.air_speed_mm_s / 1000:.2f} m/s over the ground: a running stride's flight"
    if m.airborne_s < MIN_JUMP_AIR_S:
        return f"jump: both feet are off the floor for {m.airborne_s:.2f} s at most (< {MIN_JUMP_AIR_S})"
    if m.root_rise_mm < MIN_JUMP_RISE_MM:
        return f"jump: the root rises {m.root_rise_mm:.0f} mm above standing while airborne (< {MIN_JUMP_RISE_MM:.0f})"
    return None


def _low(action: str, need: float) -> Callable[[Measures, bool], str | None]:
    def rule(m: Measures, _: bool) -> str | None:
        if m.root_drop_mm < need:
            return f"{action}: the root stays at most {m.root_drop_mm:.0f} mm below standing for 0.5 s (< {need:.0f})"
        if m.sink_mm > MAX_SINK_MM or m.low_feet_mm > MAX_LOW_FEET_MM:
            return (f"{action}: the feet leave the floor while low ({m.low_feet_mm:.0f} mm) or sink "
                    f"{m.sink_mm:.0f} mm through it: the body drops, it does not {action}")  # fmt: skip
        return None

    return rule


def _kick(m: Measures, _: bool) -> str | None:
    if m.kick_mm < MIN_KICK_MM:
        return f"kick: no ankle gets above the other knee while forward of the root ({m.kick_mm:+.0f} mm)"
    if m.net_mm > MAX_KICK_TRAVEL_MM:
        return f"kick: the body travels {m.net_mm:.0f} mm (> {MAX_KICK_TRAVEL_MM:.0f}): a stride, not a kick"
    return None


def _turn(m: Measures, _: bool) -> str | None:
    if m.max_abs_heading_deg < MIN_TURN_DEG or abs(m.heading_change_deg) < TURN_DEG:
        return (f"turn: the facing changes at most {m.max_abs_heading_deg:.0f} deg (needs {MIN_TURN_DEG:.0f}) and "
                f"ends {m.heading_change_deg:+.0f} deg from the start (needs {TURN_DEG:.0f})")  # fmt: skip
    if m.steps < 1:
        return "turn: no foot steps: the body is rotated, it does not turn"
    return None


def _stairs(sign: float) -> Callable[[Measures, bool], str | None]:
    def rule(m: Measures, _: bool) -> str | None:
        if sign * m.vertical_travel_mm < MIN_STAIRS_MM:
            need = sign * MIN_STAIRS_MM
            return f"stairs: the root ends {m.vertical_travel_mm:+.0f} mm from its start (needs {need:+.0f})"
        if m.steps < MIN_STEPS:
            return f"stairs: a foot lands {m.steps} times (< {MIN_STEPS})"
        return None

    return rule


def _sidestep(m: Measures, _: bool) -> str | None:
    along = m.forward_path_mm + m.backward_path_mm
    if m.lateral_path_mm < MIN_SIDESTEP_MM or m.lateral_path_mm < SIDESTEP_RATIO * along:
        return f"sidestep: {m.lateral_path_mm:.0f} mm sideways against {along:.0f} mm forward and back"
    if m.steps < MIN_STEPS:
        return f"sidestep: a foot lands {m.steps} times (< {MIN_STEPS}): the body slides"
    return None


def _run(direction: str = "forward", dash: bool = False) -> Callable[[Measures, bool], str | None]:
    def rule(m: Measures, _: bool) -> str | None:
        fast = None
        if dash and m.median_speed_mm_s < DASH_SPEED_MM_S:
            fast = f"not a dash: median speed {m.median_speed_mm_s / 1000:.2f} m/s (< {DASH_SPEED_MM_S / 1000})"
        return _first(_locomotion(m), _travels(direction)(m), _no_turn(m), _run_pace(m), fast)

    return rule


_RULES: tuple[tuple[str, str, Callable[[Measures, bool], str | None]], ...] = (
    ("walk", "travels >= 1 m straight ahead in steps, no turn, median speed 0.3-1.8 m/s", _walk_rule("forward")),
    ("walk-back", "as walk, travelling backwards", _walk_rule("backward")),
    ("walk-left", "as walk, travelling diagonally forward-left (12-70 deg)", _walk_rule("forward-left")),
    ("walk-right", "as walk, travelling diagonally forward-right", _walk_rule("forward-right")),
    ("walk-turn-left", "travels >= 1 m in steps at walking pace, ends facing >= 45 deg left", _walk_turn("left")),
    ("walk-turn-right", "as walk-turn-left, to the right", _walk_turn("right")),
    ("run", "travels >= 1 m straight ahead in steps, no turn, median speed >= 1.8 m/s (>= 1.2 with flight)", _run()),
    ("dash", "as run, median speed >= 2.5 m/s", _run(dash=True)),
    ("raise-up-left-hand", "on the spot; the left wrist gestures, above the head >= 0.4 s, swings <= 2 times",
     _raise("left")),
    ("raise-up-right-hand", "as raise-up-left-hand, the right wrist", _raise("right")),
    ("raise-up-both-hands", "as raise-up-left-hand, both wrists", _raise("both")),
    ("wave-left-hand", "on the spot; the left wrist gestures, swings side to side >= 3 times above the chest",
     _wave("left")),
    ("wave-right-hand", "as wave-left-hand, the right wrist", _wave("right")),
    ("wave-both-hands", "as wave-left-hand, both wrists", _wave("both")),
    ("wave", "on the spot; either wrist swings side to side >= 3 times above the chest", _wave("")),
    ("bow", "on the spot; the head drops >= 60 mm, leans >= 150 mm forward; the hips stay up; no jump", _bow),
    ("jump", "both feet off the floor >= 0.16 s, the root >= 80 mm above standing; airborne <= 2.4 m/s", _jump),
    ("sit", "the root held >= 250 mm below standing for 0.5 s, the feet on the floor", _low("sit", MIN_SIT_DROP_MM)),
    ("squat", "the root held >= 200 mm below standing for 0.5 s, the feet on the floor",
     _low("squat", MIN_SQUAT_DROP_MM)),
    ("kick", "an ankle >= 50 mm above the other knee while forward of the root; travels <= 1 m", _kick),
    ("turn", "the facing reaches >= 60 deg and ends >= 45 deg from the start, a foot stepping", _turn),
    ("sidestep", "sideways path >= 400 mm and >= the forward and backward path, in steps", _sidestep),
    ("walk-up-stairs", "the root ends >= 150 mm higher, in steps", _stairs(1.0)),
    ("walk-down-stairs", "the root ends >= 150 mm lower, in steps", _stairs(-1.0)),
)  # fmt: skip
RULES: dict[str, Rule] = {a: Rule(a, checks, fn) for a, checks, fn in _RULES}

NOT_JUDGED: dict[str, str] = {
    "punch": "a punch's reach and speed overlap a raise's and a walk's arm swing in the captured takes",
    "slash": "one captured take",
    "bye": "a one-hand farewell: waves and raises in the captured takes (either rule would mislabel half)",
    "byebye": "as bye, with both hands",
    "guide": "a pointing gesture: no measure here tells it from a raise",
    "respond": "one captured take",
    "call": "one captured take",
    "dance-short": "no single motion makes a dance",
    "dance-long": "no single motion makes a dance",
    "dance": "no single motion makes a dance",
    "climb": "needs the scene (a ladder, a wall)",
    "stretch": "no single motion makes a stretch",
    "jumping-jacks": "too few captured takes to set thresholds",
    "cartwheel": "too few captured takes to set thresholds",
    "throw": "too few captured takes to set thresholds",
    "pick-up": "needs the object",
    "balance": "no single motion makes a balance",
    "other": "not an action",
}


# (captured clips of, rule): why that rule may pass those clips: the labels truly overlap (tests/test_judge.py
# allows these, and docs/evaluation.md's confusion matrix shows them).
OVERLAPS: dict[tuple[str, str], str] = {
    ("run", "walk"): "tired, elderly and not-confident runs jog at 1.2-1.8 m/s with no flight: a walk's pace",
    ("run", "dash"): "a dash is a fast run: 80 % of captured runs are faster than 2.5 m/s",
    ("dash", "run"): "a dash is a run",
    ("walk-turn-left", "turn"): "a walking turn turns",
    ("walk-turn-right", "turn"): "a walking turn turns",
    ("turn", "walk-turn-left"): "CMU's turns include walking turns",
    ("turn", "walk-turn-right"): "CMU's turns include walking turns",
    ("wave-left-hand", "wave"): "a wave of one hand is a wave",
    ("wave-right-hand", "wave"): "a wave of one hand is a wave",
    ("wave-both-hands", "wave"): "a wave of both hands is a wave",
    ("jump", "turn"): "CMU's jumps include spinning jumps",
    ("turn", "jump"): "CMU's turns include hops and jump turns",
    ("sidestep", "jump"): "CMU's sidesteps include side hops",
    ("walk-up-stairs", "jump"): "a stair step lifts both feet off the floor the clip started on",
    ("walk-up-stairs", "sit"): "the floor is the first stair: the root is lower at the start",
    ("sit", "walk-up-stairs"): "a sit that ends standing up where it started lower",
    ("walk-left", "walk"): "Bandai's diagonal walks leave 5-80 deg off their facing: the shallowest read as straight",
    ("walk-right", "walk"): "as walk-left",
    ("walk-left", "sidestep"): "... and the steepest as sidesteps",
    ("walk-right", "sidestep"): "as walk-left",
}


def is_judged(action: str) -> bool:
    return action in RULES


def judge(action: str, positions: np.ndarray, fps: float, upper: bool = False) -> Verdict:
    """Pass or fail `positions` ((T, 21, 3) mm, y-up) as `action`. `upper`: the arms' action of a composition over
    walking legs ("waves while walking"), so the on-the-spot condition is waived. Every rule first needs the body to
    move; an action without a rule is a ValueError naming it."""
    if action not in RULES:
        why = NOT_JUDGED.get(action)
        raise ValueError(f"action {action!r} is not judged" + (f": {why}" if why else f"; one of {', '.join(RULES)}"))
    return verdict(action, measure(positions, fps), upper)


def verdict(action: str, m: Measures, upper: bool = False) -> Verdict:
    """`judge` on a motion already measured (one measurement serves every rule)."""
    if action not in RULES:
        raise ValueError(f"action {action!r} is not judged")
    reason = _moving(m) or RULES[action].fn(m, upper)
    return Verdict(action, reason is None, reason or "", m)
