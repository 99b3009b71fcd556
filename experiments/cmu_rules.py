"""The fidelity rules on CMU ground truth: for every content, how many of the real trials whose description names
that one action pass `rules.contradiction` (and, as a control, how many plain walks pass each rule).

    python experiments/cmu_rules.py --input /path/to/cmu-mocap --annotations ../shared/data/kit-ml/annotations.json

Trials are read as `kinetext prepare --source cmu` reads them (frame rate, skeleton, resampling, floor, checks);
calibration / two-person / empty descriptions are left out first, as the corpus does. Prints a markdown table.
"""

from __future__ import annotations

import argparse
from collections import defaultdict
from pathlib import Path

from kinetext.data.corpus import rules
from kinetext.data.corpus.cmu import exclusion, parse_description
from kinetext.data.corpus.measure import measure
from kinetext.data.prepare import PrepareConfig, discover, load_all

CONTENTS = (
    "jump",
    "sit",
    "squat",
    "kick",
    "walk-up-stairs",
    "walk-down-stairs",
    "sidestep",
    "walk-back",
    "turn",
    "walk",
    "walk-turn-left",
    "walk-turn-right",
    "run",
    "punch",
    "bow",
)
# Rules that hold for a whole trial when the action happens anywhere in it (a rise, a drop, a turn).
EXISTENTIAL = ("jump", "sit", "squat", "walk-up-stairs", "walk-down-stairs", "turn")
RULES_ON_WALKS = ("jump", "sit", "squat", "kick", "walk-up-stairs", "sidestep", "turn")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--input", type=Path, required=True)
    p.add_argument("--annotations", type=Path, default=None)
    p.add_argument("--workers", type=int, default=None)
    args = p.parse_args(argv)
    cfg = PrepareConfig(
        source="cmu", input=args.input, out=Path("unused"), annotations=args.annotations, workers=args.workers
    )
    loaded, _, _ = load_all(cfg, discover(cfg))
    by: dict[str, list] = defaultdict(list)
    among: dict[str, list] = defaultdict(list)
    for c in loaded:
        d = c.labels["description"]
        if exclusion(d):
            continue
        acts = parse_description(d)
        if len(acts) == 1:
            by[acts[0].content].append(measure(c.positions, cfg.fps))
        elif len(acts) > 1:
            m = measure(c.positions, cfg.fps)
            for content in {a.content for a in acts} & set(EXISTENTIAL):
                among[content].append(m)
    print("| content | trials naming only it: pass | rate | trials naming it among others: pass |")
    print("| --- | --- | --- | --- |")

    def rate(ms: list) -> tuple[str, str]:
        ok = sum(rules.contradiction(content, m, 1.0) is None for m in ms)
        return f"{ok}/{len(ms)}", (f"{100 * ok / len(ms):.0f} %" if ms else "-")

    for content in CONTENTS:
        one, one_rate = rate(by.get(content, []))
        many = rate(among[content])[0] if content in EXISTENTIAL else "(not judged)"
        print(f"| {content} | {one} | {one_rate} | {many} |")
    walks = by.get("walk", [])
    print(f"\nControl: the rules applied to the {len(walks)} plain walks (a rule that passes a walk is loose there)")
    print("| rule | walks passing |\n| --- | --- |")
    for content in RULES_ON_WALKS:
        ok = sum(rules.contradiction(content, m, 1.0) is None for m in walks)
        print(f"| {content} | {ok} ({100 * ok / max(len(walks), 1):.0f} %) |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
