"""Judge a generator's takes on a phrasings file: every sentence, several seeds, each take judged by its action's
rule (kinetext.evaluation.judge); the token family (`--masked`) or the bundled paper model (`--paper`).

    python experiments/masked_fidelity.py --masked FILE [--tokenizer FILE] --phrasings FILE.json
        [--seeds 0,1,2,3,4] [--guidance 3] [--temperature 1] [--iterations 10] [--path user|whole]
        [--out DIR] [--name NAME] [--no-snap]
    python experiments/masked_fidelity.py --paper --phrasings FILE.json [--seeds ...] [--path ...] [--out DIR]

A take: one `GenerationRequest` per sentence and seed through the generator's `run` (the road `generate` takes):
the length from the bundled model's length model (per clause), the sentence vector (the encoder the file's
`model.text` names), codes from `TokenGenerator.sample`, features from the tokenizer, positions from the origin
facing +z, fitted to the bundled model's rigid body with planted feet. `--path user` (default) is the user's road:
clauses decoded in turn and unseen words read through the lexicon; `--path whole`: the whole sentence at once, as
written. Clauses are snapped to their nearest training sentences on the user's road when the bank is built
(kinetext.generation.snap; `--no-snap`: as written). `--paper`: the bundled paper model's takes on the same road
(the same seeds). Prints the pass rate per seed and per action; use the choice set (fresh-a) to choose, the blind ones
once. `--out DIR` writes DIR/masked_fidelity.json and DIR/fidelity.json, the latter in `kinetext evaluate`'s layout
(one judgement per sentence and seed: clip `fresh:ACTION:K`, segment = the seed), so experiments/paired_fidelity.py
compares two such folders (`DIR:NAME:user`), resampling sentences with all their seeds together.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch

from kinetext.evaluation.judge import is_judged, judge
from kinetext.generation.generate import Generator
from kinetext.generation.masked import MaskedGenerator
from kinetext.generation.request import GenerationRequest


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--masked", default=None)
    ap.add_argument("--tokenizer", default=None, help="default: the one the generator file names")
    ap.add_argument("--paper", action="store_true", help="judge the bundled paper model instead")
    ap.add_argument("--name", default=None, help="the results' name in fidelity.json (default: masked / paper)")
    ap.add_argument("--phrasings", required=True)
    ap.add_argument("--seeds", default="0,1,2,3,4")
    ap.add_argument("--guidance", type=float, default=3.0)
    ap.add_argument("--temperature", type=float, default=1.0)
    ap.add_argument("--iterations", type=int, default=10)
    ap.add_argument("--path", choices=("user", "whole"), default="user")
    ap.add_argument("--no-snap", action="store_true", help="read clauses as written (no sentence snapping)")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--out", default=None)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    if args.paper == (args.masked is not None):
        raise SystemExit("give --masked FILE or --paper")
    if args.paper:
        gen = Generator.load(snap=not args.no_snap)
    else:
        decoding = {"iterations": args.iterations, "temperature": args.temperature, "guidance": args.guidance}
        gen = MaskedGenerator.load(
            args.masked, tokenizer=args.tokenizer, decoding=decoding, snap=not args.no_snap
        )  # checks the tokenizer
    user = args.path == "user"
    phrasings = json.loads(Path(args.phrasings).read_text())
    units = [(a, s) for a, pool in sorted(phrasings.items()) if is_judged(a) for s in pool]
    seeds = [int(x) for x in args.seeds.split(",")]
    if user and not args.no_snap:
        print(f"sentence snapping: {gen.snapping.note if not gen.snapping.active else 'on, ' + gen.snapping.note}")
    passed: dict[int, list[bool]] = {}
    for seed in seeds:
        requests = [GenerationRequest(s, seed=seed, split=user, lexicon=user) for _, s in units]
        takes = gen.run(requests, batch_size=32)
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
        index: dict[str, int] = {}
        keys = []
        for action, _ in units:  # fresh_fidelity.py's unit keys: the action and the sentence's index in the file
            keys.append(f"fresh:{action}:{index.get(action, 0)}")
            index[action] = index.get(action, 0) + 1
        name = args.name or ("paper" if args.paper else "masked")
        judgements = [{"clip_id": keys[k], "kind": "single", "content": action, "segment": seed, "stream": "",
                       "passed": passed[seed][k]} for seed in seeds for k, (action, _) in enumerate(units)]  # fmt: skip
        result = {"name": name, "path": "user", "judgements": judgements}
        meta = {"phrasing": f"fresh ({args.phrasings})", "seeds": seeds, "units": len(units), "args": vars(args)}
        (out / "fidelity.json").write_text(json.dumps({"meta": meta, "results": [result]}, indent=1))


if __name__ == "__main__":
    main()
