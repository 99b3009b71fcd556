"""Judge the masked token generator's takes (issue 31, before it is wired into `kinetext generate`): every sentence of
a phrasings file, several seeds, each take judged by its action's rule (kinetext.evaluation.judge).

    python experiments/masked_fidelity.py --masked FILE --tokenizer FILE --phrasings FILE.json
        [--seeds 0,1,2,3,4] [--guidance 3] [--temperature 1] [--iterations 10] [--out DIR]

A take: one `GenerationRequest` per sentence and seed through `MaskedGenerator.run` (the road `generate` takes):
the sentence's length from the bundled model's length model (`Generator.planned_frames`, capped at what the
generator makes), its MiniLM sentence vector, codes from `TokenGenerator.sample`, features from the tokenizer,
positions from the origin facing +z, fitted to the bundled model's rigid body with planted feet. Prints the pass
rate per seed and per action; use the choice sets (fresh-a) here, never the blind ones.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch

from kinetext.evaluation.judge import is_judged, judge
from kinetext.generation.masked import MaskedGenerator
from kinetext.generation.request import GenerationRequest


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--masked", required=True)
    ap.add_argument("--tokenizer", required=True)
    ap.add_argument("--phrasings", required=True)
    ap.add_argument("--seeds", default="0,1,2,3,4")
    ap.add_argument("--guidance", type=float, default=3.0)
    ap.add_argument("--temperature", type=float, default=1.0)
    ap.add_argument("--iterations", type=int, default=10)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--out", default=None)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    decoding = {"iterations": args.iterations, "temperature": args.temperature, "guidance": args.guidance}
    gen = MaskedGenerator.load(args.masked, tokenizer=args.tokenizer, decoding=decoding)  # checks the tokenizer
    phrasings = json.loads(Path(args.phrasings).read_text())
    units = [(a, s) for a, pool in sorted(phrasings.items()) if is_judged(a) for s in pool]
    seeds = [int(x) for x in args.seeds.split(",")]
    passed: dict[int, list[bool]] = {}
    for seed in seeds:
        takes = gen.run([GenerationRequest(s, seed=seed) for _, s in units], batch_size=len(units))
        verdicts = [judge(action, g.positions, g.fps).passed for (action, _), g in zip(units, takes, strict=True)]
        passed[seed] = verdicts
        print(f"seed {seed}: {np.mean(verdicts):.1%} of {len(units)} units pass")
    actions = sorted({a for a, _ in units})
    print("| action | " + " | ".join(f"seed {s}" for s in seeds) + " |")
    print("| --- |" + " ---: |" * len(seeds))
    for a in actions:
        idx = [k for k, (b, _) in enumerate(units) if b == a]
        print(f"| {a} | " + " | ".join(f"{np.mean([passed[s][k] for k in idx]):.0%}" for s in seeds) + " |")
    if args.out:
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        doc = {"units": units, "passed": {str(s): v for s, v in passed.items()}, "args": vars(args)}
        (out / "masked_fidelity.json").write_text(json.dumps(doc, indent=1))


if __name__ == "__main__":
    main()
