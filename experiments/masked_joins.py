"""The token family's clause joins (issue 31, item 4): two-clause "A, then B" sentences built from fresh set A's
phrasings of two judged actions, decoded segment by segment (each segment inpainted from the last N tokens of
the one before, N of `--joins`; 0: decoded alone and concatenated; Nb: the same, with the frames both segments decode
cross-faded) and whole (the splitter off). For each it measures

- the seams: the joint-position step |p_b - p_{b-1}| and the velocity change |p_{b+1} - 2 p_b + p_{b-1}| at the
  seam frame b (mean over the 21 joints, mm, global positions as written), beside the same within the segments
  (median and 95th percentile over every frame that does not touch a seam); and the same in the root's frame
  (positions minus the root), which leaves the trajectory out;
- the judge (kinetext.evaluation.judge): segment k's frames judged as its clause's action; the whole-sentence take
  cut at the same frames. Both have the length the length model plans for the split sentence, at most what one
  decode makes (256 frames for the cpu preset), so that the whole sentence has the same frames.

The paper model (`Generator`, the bundled checkpoint unless --paper) runs the same sentences as a reference. Then six
"A while B" pairs (`WHILE`): composed (arms from the upper clause) vs decoded whole, legs and arms judged.

    python experiments/masked_joins.py --masked FILE [--tokenizer FILE] [--phrasings experiments/phrasings/fresh-a.json]
        [--pairs walk:jump,walk:turn,...] [--per-pair 4] [--seeds 0,1] [--joins 0,1,2,1b,2b] [--paper CKPT]

Use the choice set (fresh-a) only, never the blind ones.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch

from kinetext.evaluation.judge import is_judged, judge
from kinetext.generation.clauses import split_clauses
from kinetext.generation.generate import Generator
from kinetext.generation.masked import MaskedGenerator

DEFAULT_PAIRS = "walk:jump,walk:turn,run:walk,turn:walk,walk:bow,jump:walk"


def compose(phrasings: dict[str, list[str]], pairs: list[tuple[str, str]], per_pair: int) -> list[tuple[str, str, str]]:
    """(sentence, action A, action B): phrasing i of A, ", then ", phrasing i of B (its first letter lower-cased),
    for the first `per_pair` i whose sentence the splitter cuts into exactly these two whole-body clauses."""
    out = []
    for a, b in pairs:
        found = 0
        for first, second in zip(phrasings[a], phrasings[b], strict=False):
            first, second = first.strip().rstrip(".!"), second.strip().rstrip(".!")
            sentence = f"{first}, then {second[:1].lower()}{second[1:]}"
            plan = split_clauses(sentence)
            if len(plan.segments) == 2 and not any(s.superimposed for s in plan.segments) and found < per_pair:
                out.append((sentence, a, b))
                found += 1
    return out


def steps(positions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per frame t: the position step |p_t - p_{t-1}| (t >= 1) and the velocity change |p_{t+1} - 2p_t + p_{t-1}|
    (1 <= t <= T-2), each the mean over joints (mm); NaN where undefined."""
    p = np.asarray(positions, np.float64)
    step = np.full(len(p), np.nan)
    acc = np.full(len(p), np.nan)
    step[1:] = np.linalg.norm(np.diff(p, axis=0), axis=-1).mean(-1)
    if len(p) >= 3:
        acc[1:-1] = np.linalg.norm(p[2:] - 2 * p[1:-1] + p[:-2], axis=-1).mean(-1)
    return step, acc


def seam_table(motions: list[np.ndarray], seams: list[list[int]]) -> dict[str, float]:
    """Seam vs within-segment steps over motions (global, and in the root's frame)."""
    out: dict[str, float] = {}
    for frame, name in ((False, "global"), (True, "pose")):
        at = {"step": [], "acc": []}
        within = {"step": [], "acc": []}
        for p, bs in zip(motions, seams, strict=True):
            q = p - p[:, :1] if frame else p
            step, acc = steps(q)
            near = np.zeros(len(q), bool)
            for b in bs:
                near[max(0, b - 1) : b + 2] = True
                at["step"].append(step[b])
                at["acc"].append(acc[b] if b + 1 < len(q) else np.nan)
            within["step"].extend(step[~near][1:])
            within["acc"].extend(acc[~near])
        for k in ("step", "acc"):
            w = np.asarray(within[k], float)
            w = w[np.isfinite(w)]
            s = np.asarray(at[k], float)
            s = s[np.isfinite(s)]
            out[f"{name} {k} seam"] = float(np.mean(s)) if len(s) else float("nan")
            out[f"{name} {k} within median"] = float(np.median(w)) if len(w) else float("nan")
            out[f"{name} {k} within p95"] = float(np.percentile(w, 95)) if len(w) else float("nan")
    return out


def judged(g, actions: tuple[str, str], bounds: list[int]) -> list[bool]:
    """Each part [bounds[k], bounds[k+1]) of `g` judged as actions[k]."""
    return [bool(judge(a, g.positions[bounds[k] : bounds[k + 1]], g.fps).passed) for k, a in enumerate(actions)]


def run(gen, items: list[tuple[str, str, str]], seeds: list[int]) -> dict:
    """Split and whole takes of every item and seed: seam figures, per-segment verdicts."""
    motions, seams, split_pass, whole_pass, per_action = [], [], [], [], {}
    cap = getattr(gen, "max_frames", None)  # what one decode makes: the whole sentence gets the same total
    totals = [gen.planned_frames(s) for s, _, _ in items]
    totals = [min(n, cap) if cap else n for n in totals]
    for seed in seeds:
        split = [gen.generate(s, frames=n, seed=seed) for (s, _, _), n in zip(items, totals, strict=True)]
        for (sentence, a, b), g in zip(items, split, strict=True):
            bounds = [s["start"] for s in g.segments] + [g.frames]
            if len(g.segments) != 2:
                raise ValueError(f"{sentence!r}: the splitter made {len(g.segments)} segment(s), not 2")
            motions.append(g.positions)
            seams.append(bounds[1:-1])
            verdicts = judged(g, (a, b), bounds)
            split_pass.append(verdicts)
            whole = gen.generate(sentence, frames=g.frames, seed=seed, split=False)
            whole_pass.append(judged(whole, (a, b), bounds))
            for act, v, w in zip((a, b), verdicts, whole_pass[-1], strict=True):
                per_action.setdefault(act, []).append((v, w))
    sp, wp = np.asarray(split_pass, float), np.asarray(whole_pass, float)
    return {
        "seams": seam_table(motions, seams),
        "split first": float(sp[:, 0].mean()), "split second": float(sp[:, 1].mean()),
        "whole first": float(wp[:, 0].mean()), "whole second": float(wp[:, 1].mean()),
        "per action": {a: (float(np.mean([v for v, _ in r])), float(np.mean([w for _, w in r])), len(r))
                       for a, r in sorted(per_action.items())},
    }  # fmt: skip


WHILE = (  # "A while B" pairs written here (not from a phrasings file): (sentence, legs' action, arms' action)
    ("a person walks forward while waving the right hand", "walk", "wave-right-hand"),
    ("a person waves with the left hand while walking forward", "walk", "wave-left-hand"),
    ("a person walks while raising the left hand", "walk", "raise-up-left-hand"),
    ("a person walks forward and raises the right hand at the same time", "walk", "raise-up-right-hand"),
    ("a person runs while waving both hands", "run", "wave-both-hands"),
    ("someone walks backwards while raising both hands", "walk-back", "raise-up-both-hands"),
)


def run_while(gen, items=WHILE, seeds=(0,)) -> dict:
    """Each pair composed (the splitter on) and decoded whole: the legs' action judged on the motion, the arms'
    action judged as the upper stream (`judge(..., upper=True)`: the on-the-spot condition waived)."""
    out = {"composed": [], "whole": []}
    for seed in seeds:
        for sentence, lower, upper in items:
            for mode, split in (("composed", True), ("whole", False)):
                g = gen.generate(sentence, seed=seed, split=split)
                legs = judge(lower, g.positions, g.fps).passed
                arms = judge(upper, g.positions, g.fps, upper=True).passed
                out[mode].append((bool(legs), bool(arms)))
    return {m: {"legs": float(np.mean([a for a, _ in v])), "arms": float(np.mean([b for _, b in v])), "n": len(v)}
            for m, v in out.items()}  # fmt: skip


def report(name: str, r: dict) -> None:
    s = r["seams"]
    print(f"\n### {name}")
    print("| measure (mm per frame) | at the seams | within: median | within: 95th pct |")
    print("| --- | ---: | ---: | ---: |")
    for frame in ("global", "pose"):
        for k, what in (("step", "position step"), ("acc", "velocity change")):
            label = f"{what}, {'global' if frame == 'global' else 'in the root frame'}"
            print(f"| {label} | {s[f'{frame} {k} seam']:.1f} | {s[f'{frame} {k} within median']:.1f} | "
                  f"{s[f'{frame} {k} within p95']:.1f} |")  # fmt: skip
    print(f"judge, split: first clause {r['split first']:.0%}, second {r['split second']:.0%}; "
          f"whole sentence cut at the same frames: {r['whole first']:.0%}, {r['whole second']:.0%}")  # fmt: skip
    print("per action (split / whole, n): " + ", ".join(f"{a} {v:.0%}/{w:.0%} ({n})" for a, (v, w, n) in
                                                         r["per action"].items()))  # fmt: skip


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--masked", required=True, help="a token generator file")
    ap.add_argument("--tokenizer", help="its tokenizer (default: found from its header)")
    ap.add_argument("--phrasings", default=str(Path(__file__).parent / "phrasings" / "fresh-a.json"))
    ap.add_argument("--pairs", default=DEFAULT_PAIRS, help="comma list of ACTION:ACTION")
    ap.add_argument("--per-pair", type=int, default=4)
    ap.add_argument("--seeds", default="0,1")
    ap.add_argument(
        "--joins",
        default="0,1,2,1b,2b",
        help="the joins to compare: N = N tokens inpainted, Nb = the same, cross-faded over them",
    )
    ap.add_argument("--paper", help="the paper model's checkpoint (default: the bundled one)")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--json", help="write every figure here")
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    phrasings = json.loads(Path(args.phrasings).read_text())
    pairs = [tuple(p.split(":")) for p in args.pairs.split(",")]
    for a, b in pairs:
        for act in (a, b):
            if act not in phrasings or not is_judged(act):
                raise SystemExit(f"{act!r}: not a judged action of {args.phrasings}")
    items = compose(phrasings, pairs, args.per_pair)
    seeds = [int(s) for s in args.seeds.split(",")]
    paper = Generator.load(args.paper)
    results = {}
    for join in args.joins.split(","):
        overlap, blend = int(join.rstrip("b")), join.endswith("b")
        gen = MaskedGenerator.load(args.masked, tokenizer=args.tokenizer, lengths=paper, overlap=overlap, blend=blend)
        name = f"{overlap}-token overlap" + (", cross-faded" if blend else "")
        results[name] = run(gen, items, seeds)
        report(f"token generator, {name} ({len(items)} sentences x {len(seeds)} seeds)", results[name])
    results["paper"] = run(paper, items, [0])
    report(f"paper model ({len(items)} sentences, deterministic)", results["paper"])
    default = MaskedGenerator.load(args.masked, tokenizer=args.tokenizer, lengths=paper)
    results["while"] = {"token family": run_while(default, seeds=seeds), "paper": run_while(paper)}
    print(f"\n### 'while' pairs ({len(WHILE)} sentences; legs / arms passed)")
    for who, r in results["while"].items():
        print(f"{who}: " + "; ".join(f"{m} {v['legs']:.0%} / {v['arms']:.0%} (n {v['n']})" for m, v in r.items()))
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=1) + "\n")
    return results


if __name__ == "__main__":
    main()
