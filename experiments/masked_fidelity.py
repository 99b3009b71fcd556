"""Judge the masked token generator's takes (issue 31, before it is wired into `kinetext generate`): every sentence of
a phrasings file, several seeds, each take judged by its action's rule (kinetext.evaluation.judge).

    python experiments/masked_fidelity.py --masked FILE --tokenizer FILE --phrasings FILE.json
        [--seeds 0,1,2,3,4] [--guidance 3] [--temperature 1] [--iterations 10] [--out DIR] [--name NAME]
    python experiments/masked_fidelity.py --paper --phrasings FILE.json [--seeds ...] [--out DIR] [--name NAME]

A take: the sentence's length from the bundled model's length model (`Generator.planned_frames`, capped at what the
generator makes), its sentence vector (the encoder the file's `model.text` names), codes from
`TokenGenerator.sample`, features from the tokenizer, positions from the origin facing +z, fitted to the bundled
model's rigid body with planted feet (as `generate` fits). `--paper`: the bundled paper model's takes on its user
path instead (`Generator.generate_batch`, the same seeds). Prints the pass rate per seed and per action; use the
choice sets (fresh-a) here, never the blind ones. `--out DIR` writes DIR/masked_fidelity.json and
DIR/fidelity.json, the latter in `kinetext evaluate`'s layout (one judgement per sentence and seed: clip
`fresh:ACTION:K`, segment = the seed), so experiments/paired_fidelity.py compares two such folders
(`DIR:NAME:user`), resampling sentences with all their seeds together.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch

from kinetext.evaluation.judge import is_judged, judge
from kinetext.generation.generate import Generator
from kinetext.models.masked import load_masked, sentence_encoder, tokens_for_frames
from kinetext.models.rvq import load_tokenizer
from kinetext.motion.fit import fit_motion
from kinetext.motion.representation import from_features


def takes(masked, tokenizer, frames: list[int], vectors: np.ndarray, seed: int, args) -> list[np.ndarray]:
    """One take per sentence for `seed` -> raw features (frames, 64) each."""
    factor = int(masked.tokenizer["factor"])
    max_tokens = masked.config.model.max_tokens
    lengths = [tokens_for_frames(min(n, max_tokens * factor), factor, max_tokens) for n in frames]
    codes = masked.model.sample(torch.from_numpy(vectors), lengths, [seed] * len(lengths), iterations=args.iterations,
                                temperature=args.temperature, guidance=args.guidance)  # fmt: skip
    return [tokenizer.detokenize(c.numpy(), min(n, len(c) * factor)) for c, n in zip(codes, frames, strict=True)]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--masked", default=None)
    ap.add_argument("--tokenizer", default=None)
    ap.add_argument("--paper", action="store_true", help="judge the bundled paper model (user path) instead")
    ap.add_argument("--name", default=None, help="the results' name in fidelity.json (default: masked / paper)")
    ap.add_argument("--phrasings", required=True)
    ap.add_argument("--seeds", default="0,1,2,3,4")
    ap.add_argument("--guidance", type=float, default=3.0)
    ap.add_argument("--temperature", type=float, default=1.0)
    ap.add_argument("--iterations", type=int, default=10)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--out", default=None)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    if args.paper == (args.masked is not None) or (args.masked is not None) != (args.tokenizer is not None):
        raise SystemExit("give --masked FILE --tokenizer FILE, or --paper")
    bundled = Generator.load()
    if not args.paper:
        masked = load_masked(args.masked)
        masked.check_tokenizer(args.tokenizer)
        tokenizer = load_tokenizer(args.tokenizer)
    bones, fps = bundled.bone_lengths(), bundled.fps
    phrasings = json.loads(Path(args.phrasings).read_text())
    units = [(a, s) for a, pool in sorted(phrasings.items()) if is_judged(a) for s in pool]
    sentences = [s for _, s in units]
    frames = [bundled.planned_frames(s) for s in sentences]
    vectors = None if args.paper else sentence_encoder(masked.config.model.text).encode(sentences).astype(np.float32)
    seeds = [int(x) for x in args.seeds.split(",")]
    passed: dict[int, list[bool]] = {}
    for seed in seeds:
        if args.paper:
            motions = [g.positions for g in bundled.generate_batch(sentences, seed=seed)]
        else:
            feats = takes(masked, tokenizer, frames, vectors, seed, args)
            motions = [fit_motion(from_features(f, (0.0, 0.0), 0.0), bones, fps) for f in feats]
        verdicts = [judge(action, p, fps).passed for (action, _), p in zip(units, motions, strict=True)]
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
