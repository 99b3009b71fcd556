"""Action fidelity: does a generated motion do what its sentence says? (kinetext's benchmark, not the paper's.)

Every judged unit is a labelled action that has a rule (`kinetext.evaluation.judge.RULES`; punch, dance, CMU's
"other", ... are not judged, `judge.NOT_JUDGED` says why): a single clip, each segment of a sequential composition
("A, then B"), and both streams of a superimposed one ("A while B": the leg action on the whole motion, the arm action
on the same motion with the on-the-spot condition waived, since the legs walk). A unit passes when the judge's rule
for its action passes (`kinetext.evaluation.judge.judge`), on ground truth and generations alike, each cut at the
same relative segment bounds (the ground truth's, scaled to the motion's length).

A clip whose text is a human's (KIT-ML's sentence, label "kitml_ids") is judged on what that sentence names, not on
its label alone: the label comes from CMU's description and the motion, and a sentence may name another action or
none ("A person is dancing." on a trial labelled walk-turn-left). `human_sentence_content` reads the sentence with
the corpus's own clause rules (`kinetext.data.corpus.cmu.parse_description`): the label is judged when the sentence
names it (a walking turn: "walk" and a turn to the same side count), and not judged otherwise. So a walk the motion
refined into a turn, a side or a backward walk that the sentence does not name is not judged either: the rule of
"walk" wants a straight walk forward, which "A person walks with an injured leg." on a turning trial does not say.

Two paths are scored per checkpoint:
- `user`: what `kinetext generate SENTENCE` does: the first held-out phrasing of the item (never seen in
  training), the model's own start (the pose predicted from the sentence, or its default pose), the length from
  the checkpoint's length model, the clause splitter on ("A, then B" decoded clause by clause; segment bounds
  from the splitter), words the model never saw read through WordNet where the checkpoint holds its training
  vocabulary (`kinetext.text.lexicon`). `user-whole` is the same with the splitter off (the whole sentence decoded
  at once). Both judge a sequential unit on the ground truth's segment bounds scaled to the generation's length.
- `paper`: the evaluation path of the paper: the same phrasing as written, the ground truth's first pose and length,
  the whole sentence.
Per action the report gives the number of units, ground truth's pass rate, the model's, and the medians of the
action's key quantity (`KEY_QUANTITY`), with 95 % Wilson intervals on the rates.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

from kinetext.atomic import atomic_path, write_new_text
from kinetext.data.corpus.cmu import parse_description
from kinetext.evaluation.judge import is_judged
from kinetext.evaluation.judge import judge as judge_action
from kinetext.evaluation.judge_measures import Measures

PATHS = ("user", "user-whole", "paper")
# The measured quantity reported per action (judge_measures.Measures field, unit); anything else: body_motion_mm.
KEY_QUANTITY: dict[str, tuple[str, str]] = {
    "walk": ("median_speed_mm_s", "mm/s"),
    "run": ("median_speed_mm_s", "mm/s"),
    "dash": ("median_speed_mm_s", "mm/s"),
    "walk-turn-left": ("heading_change_deg", "deg"),
    "walk-turn-right": ("heading_change_deg", "deg"),
    "walk-back": ("median_speed_mm_s", "mm/s"),
    "walk-left": ("travel_heading_deg", "deg"),
    "walk-right": ("travel_heading_deg", "deg"),
    "raise-up-left-hand": ("left_over_head_mm", "mm"),
    "raise-up-right-hand": ("right_over_head_mm", "mm"),
    "raise-up-both-hands": ("both_over_head_mm", "mm"),
    "wave-left-hand": ("left_reversals", "swings"),
    "wave-right-hand": ("right_reversals", "swings"),
    "wave-both-hands": ("both_reversals", "swings"),
    "wave": ("either_reversals", "swings"),
    "bow": ("head_drop_mm", "mm"),
    "jump": ("root_rise_mm", "mm"),
    "sit": ("root_drop_mm", "mm"),
    "squat": ("root_drop_mm", "mm"),
    "kick": ("kick_mm", "mm"),
    "turn": ("max_abs_heading_deg", "deg"),
    "walk-up-stairs": ("vertical_travel_mm", "mm"),
    "walk-down-stairs": ("vertical_travel_mm", "mm"),
    "sidestep": ("lateral_path_mm", "mm"),
}
FREQUENT_TAKES = 100  # the targets: actions with at least this many training takes ...
FREQUENT_TARGET = 0.9  # ... pass on >= 90 % as many units as ground truth
RARE_TARGET = 0.5  # every other action: >= 50 %
TURN_ERROR_DEG = 25.0  # turning units: median |heading error| <= 25 deg
CONFUSION_RATE = 0.05  # left / right confused on <= 5 % of turning units
RUN_SPEED_RATIO = 0.7  # running: median speed >= 70 % of ground truth's


@dataclass(frozen=True)
class Unit:
    """One judged action of one test item."""

    clip_id: str
    kind: str  # single / sequential / superimposed
    content: str  # the action label judged
    segment: int  # index of the segment (sequential), 0 otherwise
    stream: str  # "" (whole body), "lower" or "upper" (superimposed)


@dataclass
class Judgement:
    unit: Unit
    passed: bool
    reason: str  # why it failed ("" when it passed)
    value: float  # the action's key quantity
    heading_deg: float  # heading change (for turn errors)


@dataclass
class FidelityItem:
    clip_id: str
    kind: str
    sentence: str  # the phrasing generated from
    units: list[Unit]
    positions: np.ndarray  # ground truth (T, 21, 3) mm
    features: np.ndarray  # ground truth raw (T, 64)
    bounds: list[tuple[int, int]]  # ground truth's segment bounds in frames (one per sequential segment)


def key_value(content: str, m: Measures) -> float:
    name = KEY_QUANTITY.get(content, ("body_motion_mm", "mm"))[0]
    if name.startswith(("both_", "either_")):
        pick = min if name.startswith("both_") else max
        field_ = name.split("_", 1)[1]
        return float(pick(getattr(m, f"left_{field_}"), getattr(m, f"right_{field_}")))
    return float(getattr(m, name))


def judge(unit: Unit, positions: np.ndarray, fps: float) -> Judgement:
    """Pass or fail one unit on a (T, 21, 3) motion (the whole motion, or the unit's segment of it); the upper
    stream of a superimposed item (the arms' action over walking legs) waives the on-the-spot condition."""
    v = judge_action(unit.content, positions, fps, upper=unit.stream == "upper")
    return Judgement(unit, v.passed, v.reason, key_value(unit.content, v.measures), v.measures.heading_change_deg)


PHRASINGS = ("held-out", "training")


def human_sentence_content(content: str, sentence: str) -> str | None:
    """`content` where the human-written `sentence` names it (a walking turn also as a walk and a turn to its side,
    "turns right and walks"), else None: the sentence names another action or none, and the unit is not judged."""
    actions = parse_description(sentence)
    if content in {a.content for a in actions}:
        return content
    if content.startswith("walk-turn-"):
        side = content.removeprefix("walk-turn-")
        if any(a.content == "walk" for a in actions) and any(a.content == "turn" and a.side == side for a in actions):
            return content
    return None


def items_from_store(
    store,
    split: str = "test",
    max_items: int | None = None,
    seed: int = 0,
    phrasing: str = "held-out",
    source: str | None = None,
) -> list[FidelityItem]:
    """The judged items of a split: every clip with an action label, with the first of its held-out phrasings
    (`test_sentences`; the first training phrasing where a clip has none, e.g. every CMU trial), or with
    `phrasing="training"` the first of its training phrasings (a diagnosis: the motion the model learnt, without
    the words it never saw). `source`: only the clips of that dataset ("bandai", "cmu") of a several-source store."""
    if phrasing not in PHRASINGS:
        raise ValueError(f"fidelity phrasing must be one of {PHRASINGS}, got {phrasing!r}")
    out: list[FidelityItem] = []
    for ci in store.split(split):  # actions without a rule (punch, CMU's "other", "dance", ...) are not judged
        rec = store.clips[ci]
        if source is not None and rec.source != source:
            continue
        content = str(rec.labels.get("content", ""))
        if not content or not (rec.test_sentences or rec.sentences):
            continue
        sentence = (rec.sentences if phrasing == "training" else rec.test_sentences or rec.sentences)[0]
        kind = rec.kind
        bounds: list[tuple[int, int]] = [(0, rec.frames)]
        if kind == "sequential":
            names = content.split(">")
            segs = [s for s in rec.segments if "stream" not in s]
            if len(segs) != len(names):
                continue
            units = [Unit(rec.id, kind, c, k, "") for k, c in enumerate(names) if is_judged(c)]
            bounds = [(int(s["start"]), int(s["end"])) for s in segs]
        elif kind == "superimposed":
            lower, upper = rec.labels.get("lower_content"), rec.labels.get("upper_content")
            if not lower or not upper:
                continue
            units = [
                Unit(rec.id, kind, str(c), 0, stream)
                for c, stream in ((lower, "lower"), (upper, "upper"))
                if is_judged(c)
            ]
        else:
            if rec.labels.get("kitml_ids") and is_judged(content):  # a human's sentence: judged on what it names
                content = human_sentence_content(content, sentence) or ""
            units = [Unit(rec.id, kind, content, 0, "")] if content and is_judged(content) else []
        if not units:
            continue
        out.append(
            FidelityItem(
                rec.id,
                kind,
                sentence,
                units,
                np.asarray(store.clip_positions(ci), dtype=np.float32),
                np.asarray(store.clip_features(ci), dtype=np.float32),
                bounds,
            )
        )
    if max_items is not None and len(out) > max_items:
        keep = np.sort(np.random.default_rng(seed).choice(len(out), max_items, replace=False))
        out = [out[i] for i in keep]
    return out


def _segments(positions: np.ndarray, bounds: Sequence[tuple[int, int]]) -> list[np.ndarray]:
    return [positions[a : max(b, a + 1)] for a, b in bounds]


def judge_motion(item: FidelityItem, positions: np.ndarray, bounds: Sequence[tuple[int, int]], fps: float):
    """Judge every unit of `item` on one motion, with that motion's own segment bounds (sequential items)."""
    if item.kind == "sequential":
        pieces = _segments(positions, bounds)
        out = []
        for u in item.units:
            if u.segment < len(pieces) and len(pieces[u.segment]) >= 2:
                out.append(judge(u, pieces[u.segment], fps))
            else:  # the generation has no such segment (e.g. the splitter found fewer clauses)
                out.append(Judgement(u, False, "no such segment in the generation", math.nan, math.nan))
        return out
    return [judge(u, positions, fps) for u in item.units]


def _scaled_bounds(bounds: Sequence[tuple[int, int]], n_gt: int, n: int) -> list[tuple[int, int]]:
    edges = [bounds[0][0]] + [b for _, b in bounds]
    scaled = [int(round(e * n / max(n_gt, 1))) for e in edges]
    return [(scaled[k], scaled[k + 1]) for k in range(len(bounds))]


def generate_path(generator, items: Sequence[FidelityItem], path: str, batch_size: int = 32):
    """Generate every item along `path` -> a list of (positions, segment bounds) per item. The paper path: the
    ground truth's length and first pose (a family that starts from its own pose: its own start, seed 0)."""
    if path not in PATHS:
        raise ValueError(f"fidelity path must be one of {PATHS}, got {path!r}")
    sentences = [it.sentence for it in items]
    if path in ("user", "user-whole"):
        gens = generator.generate_batch(sentences, split=path == "user", batch_size=batch_size)
        out = []
        # the ground truth's bounds scaled to the generation's length, so both are cut alike (the splitter's own
        # bounds would judge the generation on other frames than its ground truth)
        return [
            (g.positions, _scaled_bounds(it.bounds, len(it.positions), g.frames))
            for it, g in zip(items, gens, strict=True)
        ]
    out: list[tuple[np.ndarray, list[tuple[int, int]]] | None] = [None] * len(items)
    by_len: dict[int, list[int]] = {}
    for i, it in enumerate(items):
        by_len.setdefault(len(it.features), []).append(i)
    from kinetext.evaluation.pipeline import takes_initial_pose

    told = takes_initial_pose(generator)  # False: a family that starts from its own pose (the token family)
    for n, idx in by_len.items():
        gens = generator.generate_batch(
            [sentences[i] for i in idx],
            frames=n,
            split=False,
            batch_size=batch_size,
            initial_poses=np.stack([items[i].features[0] for i in idx]) if told else None,
            lexicon=False,  # the paper reads the sentence as written
        )
        for i, g in zip(idx, gens, strict=True):
            out[i] = (g.positions, list(items[i].bounds))
    return out  # type: ignore[return-value]


def wilson(k: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """95 % Wilson score interval of a rate k / n."""
    if n == 0:
        return (math.nan, math.nan)
    p = k / n
    d = 1 + z * z / n
    c = (p + z * z / (2 * n)) / d
    h = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / d
    return (max(0.0, c - h), min(1.0, c + h))


@dataclass
class ActionRow:
    action: str
    units: int
    gt_pass: float
    model_pass: float
    model_ci: tuple[float, float]
    ratio: float  # model / ground truth pass rate
    quantity: str
    gt_median: float
    model_median: float


@dataclass
class PathResult:
    name: str  # checkpoint display name
    path: str
    rows: list[ActionRow]
    overall: float  # pass rate over all units
    overall_gt: float
    turn_error_deg: float  # median |generated - ground truth heading change| over turning units
    confusion: float  # share of turning units turning the wrong way (|change| >= 45 deg, opposite sign)
    run_speed_ratio: float  # median generated / ground truth speed over run units
    per_kind: dict[str, float] = field(default_factory=dict)  # pass rate per item kind
    judgements: list[dict] = field(default_factory=list)
    body: dict[str, dict[str, dict[str, float]]] = field(default_factory=dict)  # action -> gt/model -> figure


BODY_FIGURES = (("skate", "skating", "{:.2f}"), ("float_mm", "lowest joint", "{:.0f} mm"),
                ("toe_p95_mm", "toe p95", "{:.0f} mm"), ("jerk_mean", "jerk", "{:.0f} m/s³"))  # fmt: skip


BODY_NOTE = (
    "Skating: share of toe steps within 50 mm of the floor that move faster than 0.5 m/s (height-based contact); "
    "lowest joint: median over frames; toe p95: 95th percentile of toe height; jerk: mean."
)


def body_by_action(items: Sequence[FidelityItem], motions: Sequence[np.ndarray], fps: float) -> dict:
    """Per action of the single items: the mean of `plausibility.body_of_action` over ground truth's clips and over
    the generations, {action: {"gt": {...}, "model": {...}, "clips": n}}."""
    from kinetext.evaluation.plausibility import body_of_action

    acc: dict[str, dict[str, list[dict]]] = {}
    for it, pos in zip(items, motions, strict=True):
        if it.kind == "single" and len(it.units) == 1 and len(pos) >= 4 and len(it.positions) >= 4:
            a = acc.setdefault(it.units[0].content, {"gt": [], "model": []})
            a["gt"].append(body_of_action(it.positions, fps))
            a["model"].append(body_of_action(pos, fps))
    out = {}
    for action, d in acc.items():
        out[action] = {k: {f: float(np.nanmean([x[f] for x in v])) for f, _, _ in BODY_FIGURES} for k, v in d.items()}
        out[action]["clips"] = len(d["gt"])
    return out


def summarise(
    name: str,
    path: str,
    gt: Sequence[Judgement] | None,
    gen: Sequence[Judgement],
    train_takes: dict[str, int] | None = None,
    captured: dict[str, tuple[int, float]] | None = None,
) -> PathResult:
    """Per-action rates and medians from paired ground-truth / generated judgements (same units, same order). With
    `gt=None` (sentences with no ground truth of their own) the ground-truth rate is `captured`'s: (clips, share of
    the split's captured clips of the action passing), and the medians and turn errors are the generation's alone."""
    if gt is None:
        nan = Judgement(Unit("", "", "", 0, ""), False, "", math.nan, math.nan)
        rates = captured or {}
        gt = [replace(nan, unit=j.unit, passed=rates.get(j.unit.content, (0, math.nan))[1] >= 0.5) for j in gen]
        result = summarise(name, path, gt, gen, train_takes)
        for row in result.rows:
            row.gt_pass = rates.get(row.action, (0, math.nan))[1]
            row.ratio = row.model_pass / row.gt_pass if row.gt_pass else math.nan
        result.overall_gt = math.nan
        for j in result.judgements:
            j.pop("gt_passed", None)
        return result
    rows = []
    actions = sorted({j.unit.content for j in gt}, key=lambda a: (-(train_takes or {}).get(a, 0), a))
    for a in actions:
        pairs = [(g, m) for g, m in zip(gt, gen, strict=True) if g.unit.content == a]
        n = len(pairs)
        kg = sum(g.passed for g, _ in pairs)
        km = sum(m.passed for _, m in pairs)
        rows.append(
            ActionRow(
                a,
                n,
                kg / n,
                km / n,
                wilson(km, n),
                (km / kg) if kg else math.nan,
                KEY_QUANTITY.get(a, ("pose_motion_mm", "mm"))[0],
                float(np.nanmedian([g.value for g, _ in pairs])),
                float(np.nanmedian([m.value for _, m in pairs])) if any(np.isfinite(m.value) for _, m in pairs)
                else math.nan,
            )
        )  # fmt: skip
    turns = [(g, m) for g, m in zip(gt, gen, strict=True) if g.unit.content.startswith("walk-turn-")]
    err = [abs(m.heading_deg - g.heading_deg) for g, m in turns if np.isfinite(m.heading_deg)]
    wrong = [
        (m.heading_deg > 45 if g.unit.content.endswith("right") else m.heading_deg < -45)
        for g, m in turns
        if np.isfinite(m.heading_deg)
    ]
    runs = [(g, m) for g, m in zip(gt, gen, strict=True) if g.unit.content == "run" and g.value > 0]
    kinds = sorted({j.unit.kind for j in gt})
    return PathResult(
        name,
        path,
        rows,
        float(np.mean([m.passed for m in gen])) if gen else math.nan,
        float(np.mean([g.passed for g in gt])) if gt else math.nan,
        float(np.median(err)) if err else math.nan,
        float(np.mean(wrong)) if wrong else math.nan,
        float(np.median([m.value / g.value for g, m in runs if np.isfinite(m.value)])) if runs else math.nan,
        {k: float(np.mean([m.passed for m in gen if m.unit.kind == k])) for k in kinds},
        [
            {**asdict(m.unit), "passed": m.passed, "reason": m.reason, "value": m.value, "gt_passed": g.passed}
            for g, m in zip(gt, gen, strict=True)
        ],
    )


def train_takes(store, source: str | None = None) -> dict[str, int]:
    """Training takes per action: single clips of the training split (of `source` only, if given) by content."""
    counts: dict[str, int] = {}
    for ci in store.split("train"):
        rec = store.clips[ci]
        if rec.kind == "single" and (source is None or rec.source == source):
            c = str(rec.labels.get("content", ""))
            counts[c] = counts.get(c, 0) + 1
    return counts


def evaluate_fidelity(
    generators: dict[str, object],
    store,
    split: str = "test",
    paths: Sequence[str] = PATHS,
    max_items: int | None = None,
    seed: int = 0,
    phrasing: str = "held-out",
    source: str | None = None,
) -> tuple[list[PathResult], dict]:
    """Score each named `Generator` on every path -> (results, metadata incl. ground truth's judgements);
    `source`: the items (and the training takes of the targets) of one dataset of the store only."""
    items = items_from_store(store, split, max_items, seed, phrasing, source)
    if not items:
        of = f" of source {source!r}" if source else ""
        raise ValueError(f"{getattr(store, 'path', 'store')}: split {split!r} has no items{of} with an action label")
    fps = float(store.fps)
    gt = [j for it in items for j in judge_motion(it, it.positions, it.bounds, fps)]
    takes = train_takes(store, source)
    results = []
    for name, gen in generators.items():
        for path in paths:
            motions = generate_path(gen, items, path)
            judged = [j for it, (pos, b) in zip(items, motions, strict=True) for j in judge_motion(it, pos, b, fps)]
            results.append(summarise(name, path, gt, judged, takes))
            results[-1].body = body_by_action(items, [pos for pos, _ in motions], fps)
    meta = {"split": split, "phrasing": phrasing, "items": len(items), "units": len(gt), "fps": fps,
            "train_takes": takes, "source": source or "all"}  # fmt: skip
    return results, meta


def targets(result: PathResult, takes: dict[str, int]) -> list[tuple[str, bool, str]]:
    """Issue 17's targets for one (checkpoint, path): (target, met, the measured figure)."""
    out = []
    for r in result.rows:
        if r.units == 0 or not r.gt_pass:
            continue
        frequent = takes.get(r.action, 0) >= FREQUENT_TAKES
        want = FREQUENT_TARGET if frequent else RARE_TARGET
        out.append((f"{r.action}: pass >= {want:.0%} of ground truth's", r.ratio >= want, f"{r.ratio:.0%}"))
    if np.isfinite(result.turn_error_deg):
        out.append(
            (f"turns: median heading error <= {TURN_ERROR_DEG:.0f} deg", result.turn_error_deg <= TURN_ERROR_DEG,
             f"{result.turn_error_deg:.0f} deg")
        )  # fmt: skip
        out.append(
            (f"turns: left/right confused <= {CONFUSION_RATE:.0%}", result.confusion <= CONFUSION_RATE,
             f"{result.confusion:.1%}")
        )  # fmt: skip
    if np.isfinite(result.run_speed_ratio):
        out.append(
            (f"run: median speed >= {RUN_SPEED_RATIO:.0%} of ground truth's", result.run_speed_ratio >= RUN_SPEED_RATIO,
             f"{result.run_speed_ratio:.0%}")
        )  # fmt: skip
    return out


def _fmt(v: float, unit: str) -> str:
    if not np.isfinite(v):
        return "n/a"
    return f"{v / 1000:.2f} m/s" if unit == "mm/s" else f"{v:.0f} {unit}"


def _of_source(meta: dict) -> str:
    source = meta.get("source", "all")
    return "" if source == "all" else f" ({source} clips only)"


def markdown(results: Sequence[PathResult], meta: dict) -> str:
    """The report: one table per path with a column pair per checkpoint, then the targets per checkpoint."""
    takes = meta.get("train_takes", {})
    lines = [
        f"# Action fidelity ({meta['split']} split{_of_source(meta)}, {meta.get('phrasing', 'held-out')} phrasings: "
        f"{meta['items']} items, {meta['units']} judged actions)",
        "",
        "Pass = the judge's rule for the action passes (kinetext.evaluation.judge; `kinetext judge --list`). "
        "Rates: share of units passing (model's 95 % Wilson interval in brackets); medians of the action's key "
        f"quantity. Training takes = single training clips of that action. Body fit: {meta.get('fit', 'n/a')}. "
        f"Unseen words: {meta.get('lexicon', 'n/a')}." + (f" {meta['own_start']}." if meta.get("own_start") else ""),
    ]
    names = list(dict.fromkeys(r.name for r in results))
    for path in dict.fromkeys(r.path for r in results):
        res = [r for r in results if r.path == path]
        lines += ["", f"## Path `{path}`", ""]
        head = "| action | takes | units | quantity | GT pass | GT median |"
        sep = "| --- | ---: | ---: | --- | ---: | ---: |"
        for n in names:
            head += f" {n} pass | {n} median |"
            sep += " ---: | ---: |"
        lines += [head, sep]
        for k, row in enumerate(res[0].rows):
            unit = KEY_QUANTITY.get(row.action, ("", "mm"))[1]
            line = (
                f"| {row.action} | {takes.get(row.action, 0)} | {row.units} | {row.quantity} | {row.gt_pass:.0%} | "
                f"{_fmt(row.gt_median, unit)} |"
            )
            for r in res:
                x = r.rows[k]
                line += (
                    f" {x.model_pass:.0%} [{x.model_ci[0]:.0%}, {x.model_ci[1]:.0%}] | {_fmt(x.model_median, unit)} |"
                )
            lines.append(line)
        line = f"| **all** | | {res[0].rows and sum(x.units for x in res[0].rows)} | | {res[0].overall_gt:.0%} | |"
        for r in res:
            line += f" **{r.overall:.0%}** | |"
        lines.append(line)
        lines.append("")
        for r in res:
            kinds = ", ".join(f"{k} {v:.0%}" for k, v in r.per_kind.items())
            lines.append(
                f"- {r.name}: by kind {kinds}; turns: median |heading error| {r.turn_error_deg:.0f} deg, "
                f"left/right confused {r.confusion:.1%}; run: median speed {r.run_speed_ratio:.0%} of ground truth's"
            )
    for r in results:
        if r.path != "user" or not r.body:
            continue
        lines += ["", f"## Body per action: {r.name}, path `user` (captured -> generated, single items)", "",
                  "| action | clips | " + " | ".join(t for _, t, _ in BODY_FIGURES) + " |",
                  "| --- | ---: |" + " ---: |" * len(BODY_FIGURES)]  # fmt: skip
        for action, d in sorted(r.body.items()):
            cells = [f"{fmt.format(d['gt'][f])} -> {fmt.format(d['model'][f])}" for f, _, fmt in BODY_FIGURES]
            lines.append(f"| {action} | {d['clips']} | " + " | ".join(cells) + " |")
        lines.append("")
        lines.append(BODY_NOTE)
    lines += ["", "## Targets (issue 17), path `user`", ""]
    for r in results:
        if r.path != "user":
            continue
        checks = targets(r, takes)
        met = sum(ok for _, ok, _ in checks)
        lines.append(f"- **{r.name}**: {met} of {len(checks)} met")
        lines += [f"  - {'met' if ok else 'MISSED'}: {t} ({v})" for t, ok, v in checks]
    return "\n".join(lines) + "\n"


def figure(results: Sequence[PathResult], path: Path, which: str = "user", overwrite: bool = False) -> None:
    """Bars of the pass rate per action: ground truth and each checkpoint, on one path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    res = [r for r in results if r.path == which]
    if not res:
        return
    actions = [row.action for row in res[0].rows]
    x = np.arange(len(actions))
    w = 0.8 / (len(res) + 1)
    fig, ax = plt.subplots(figsize=(max(8, 0.55 * len(actions)), 4.2))
    ax.bar(x, [row.gt_pass for row in res[0].rows], w, label="ground truth", color="0.6")
    for k, r in enumerate(res, start=1):
        ax.bar(x + k * w, [row.model_pass for row in r.rows], w, label=r.name)
    ax.set_xticks(x + w * len(res) / 2, actions, rotation=60, ha="right", fontsize=8)
    ax.set_ylabel("share of units passing")
    ax.set_ylim(0, 1.05)
    ax.set_title(f"Action fidelity, path '{which}'")
    ax.legend(fontsize=8)
    fig.tight_layout()
    with atomic_path(path, suffix=".png", exclusive=not overwrite) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)


def write_report(results: Sequence[PathResult], meta: dict, out_dir: Path, overwrite: bool = False) -> list[Path]:
    """fidelity.md, fidelity.json and fidelity.png (path `user`) in `out_dir`, each written atomically through an
    owned temporary; an existing one is refused (at the rename) unless `overwrite`."""
    out_dir.mkdir(parents=True, exist_ok=True)
    md = out_dir / "fidelity.md"
    js = out_dir / "fidelity.json"
    png = out_dir / "fidelity.png"
    for p, text in (
        (md, markdown(results, meta)),
        (js, json.dumps({"meta": meta, "results": [asdict(r) for r in results]}, indent=1, default=float)),
    ):
        write_new_text(p, text, overwrite)
    figure(results, png, overwrite=overwrite)
    return [md, js, png]


def run_fidelity(
    checkpoints: Sequence[str],
    store_path: str,
    out_dir: Path,
    split: str = "test",
    paths: Sequence[str] = PATHS,
    names: Sequence[str] | None = None,
    max_items: int | None = None,
    seed: int = 0,
    phrasing: str = "held-out",
    fit: bool = True,
    trust: bool = False,
    source: str | None = None,
    lexicon: bool = True,
    overwrite: bool = False,
) -> tuple[str, list[Path]]:
    """`kinetext evaluate CHECKPOINT... --fidelity`: load, score, write -> (markdown, written files). `fit`:
    judge the generations as written (fitted to the rigid body with planted feet, the default) or unfitted.
    `lexicon`: the user paths read unseen words through WordNet as `kinetext generate` does (False: as written)."""
    from kinetext.data.store import DatasetStore
    from kinetext.generation.generate import DEFAULT_FIT, Generator

    if names and len(names) != len(checkpoints):
        raise ValueError(f"--names has {len(names)} names for {len(checkpoints)} checkpoints")
    store = DatasetStore.open(store_path)
    gens: dict[str, object] = {}
    for k, path in enumerate(checkpoints):
        name = names[k] if names else Path(path).stem
        base, n = name, 2
        while name in gens:
            name, n = f"{base} ({n})", n + 1
        gen = Generator.load(path, fit=DEFAULT_FIT if fit else None, trust=trust, lexicon=lexicon)
        if not fit:
            gen.fit = None  # the token family's `load` reads fit=None as "the length model's fit"
        gens[name] = gen
    from kinetext.evaluation.pipeline import takes_initial_pose

    results, meta = evaluate_fidelity(gens, store, split, paths, max_items, seed, phrasing, source)
    own = [n for n, g in gens.items() if not takes_initial_pose(g)]
    if own:
        meta["own_start"] = (
            f"{', '.join(own)}: the token family, take seed 0 of every sentence; on the paper path from its own "
            "start pose (it takes no initial pose), the ground truth's length"
        )
    meta["checkpoints"] = dict(zip(gens, [str(c) for c in checkpoints], strict=True))
    meta["store"] = str(store_path)
    meta["fit"] = "rigid body, planted feet" if fit else "none (positions as predicted)"
    meta["lexicon"] = "user paths: unseen words read through WordNet" if lexicon else "none (words as written)"
    return markdown(results, meta), write_report(results, meta, out_dir, overwrite)
