"""MultiModality and Diversity of the token family's takes (issue 31, item 3), by the field's definitions (Guo et al.
2020, "Action2Motion"; 2022, "Generating diverse and natural 3D human motions from text"), on the embeddings of
kinetext's own text-motion evaluator (kinetext.evaluation.evaluator; its `multimodality` and `diversity`):

- Diversity: the mean distance between the embeddings of randomly paired motions of a set (up to 300 pairs);
- MultiModality: the mean distance between random pairs (10) of motions made for the same text.

Rows, each a mean with a 95 % CI over `--replications` draws:
- captured: the validation clips of fresh set A's actions (label `content`), one group per action of `--takes`
  clips drawn at random (actions with fewer clips are left out of MultiModality): the take-to-take spread of
  captured motion is the spread between different captures of one action (other styles, other performers);
- token family: every sentence of fresh set A, `--takes` takes (seeds 0..K-1) each; Diversity over the seed-0 takes;
- token family, across phrasings: the seed-0 takes of one action's sentences as the group (what the wording moves);
- paper model: one take per sentence (deterministic: MultiModality 0, checked on seeds 0 and 1).

    python experiments/masked_takes.py --masked FILE --data STORE [--evaluator STORE/evaluator.safetensors]
        [--tokenizer FILE] [--phrasings experiments/phrasings/fresh-a.json] [--takes 10] [--replications 20]

Use the choice set (fresh-a) and validation clips only, never the blind sets or test clips.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch

from kinetext.evaluation.evaluator import TextMotionEvaluator, diversity, estimate, multimodality
from kinetext.evaluation.evaluator.model import MIN_MOTION_FRAMES


def captured_groups(store, actions: list[str], split: str = "val") -> dict[str, list[np.ndarray]]:
    """{action: positions of each `split` clip labelled with it} (single captured clips, not synthesised)."""
    out: dict[str, list[np.ndarray]] = {a: [] for a in actions}
    for ci in store.split(split):
        clip = store.clips[ci]
        action = (clip.labels or {}).get("content")
        if action in out and not clip.synthesised and clip.frames >= MIN_MOTION_FRAMES:
            out[action].append(np.asarray(store.clip_positions(ci)))
    return {a: m for a, m in out.items() if m}


def spread(groups: np.ndarray, flat: np.ndarray, replications: int, seed: int) -> dict[str, object]:
    """Diversity over `flat` (N, D) and MultiModality over `groups` (M, S, D), each over `replications` draws."""
    rng = np.random.default_rng(seed)
    div = [diversity(flat, rng) for _ in range(replications)]
    mm = [multimodality(groups, rng) for _ in range(replications)] if len(groups) else []
    return {"Diversity": estimate(div), "MultiModality": estimate(mm), "motions": len(flat), "groups": len(groups)}


def measure(masked, paper, store, evaluator: TextMotionEvaluator, phrasings: dict[str, list[str]], takes: int = 10,
            replications: int = 20, seed: int = 0, batch_size: int = 64) -> dict[str, dict]:  # fmt: skip
    """Every row of the table (module docstring)."""
    actions = sorted(phrasings)
    sentences = [s for a in actions for s in phrasings[a]]
    action_of = [a for a in actions for _ in phrasings[a]]
    rows: dict[str, dict] = {}

    captured = captured_groups(store, actions)
    flat = evaluator.embed_positions([m for a in sorted(captured) for m in captured[a]])
    emb = {a: evaluator.embed_positions(captured[a]) for a in sorted(captured)}
    rng = np.random.default_rng([seed, 1])
    enough = [a for a in sorted(emb) if len(emb[a]) >= takes]
    groups = np.stack([emb[a][rng.choice(len(emb[a]), takes, replace=False)] for a in enough]) if enough else []
    rows["captured (validation clips)"] = spread(np.asarray(groups), flat, replications, seed) | {
        "actions": {a: len(captured[a]) for a in sorted(captured)}
    }

    by_seed = []
    for k in range(takes):
        gens = masked.generate_batch(sentences, seeds=[k] * len(sentences), batch_size=batch_size)
        by_seed.append(evaluator.embed_positions([g.positions for g in gens]))
    token = np.stack(by_seed, axis=1)  # (M, K, D)
    rows[f"token family ({takes} takes per sentence)"] = spread(token, token[:, 0], replications, seed)
    per_action = [np.asarray([token[i, 0] for i in range(len(sentences)) if action_of[i] == a]) for a in actions]
    size = min(len(p) for p in per_action)
    across = np.stack([p[:size] for p in per_action])
    rows["token family, across one action's phrasings (seed 0)"] = spread(across, token[:, 0], replications, seed)

    first = paper.generate_batch(sentences, seed=0, batch_size=batch_size)
    second = paper.generate_batch(sentences, seed=1, batch_size=batch_size)
    same = all(np.array_equal(a.positions, b.positions) for a, b in zip(first, second, strict=True))
    p_emb = evaluator.embed_positions([g.positions for g in first])
    paper_groups = np.stack([p_emb, evaluator.embed_positions([g.positions for g in second])], axis=1)
    rows["paper model (one take per sentence)"] = spread(paper_groups, p_emb, replications, seed) | {
        "seeds 0 and 1 identical": same
    }
    return rows


def table(rows: dict[str, dict]) -> str:
    lines = ["| motions | Diversity | MultiModality | motions (groups) |", "| --- | ---: | ---: | ---: |"]
    for name, r in rows.items():
        lines.append(f"| {name} | {r['Diversity']} | {r['MultiModality']} | {r['motions']} ({r['groups']}) |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--masked", required=True, help="a token generator file")
    ap.add_argument("--tokenizer", help="its tokenizer (default: found from its header)")
    ap.add_argument("--data", required=True, help="the store (its validation clips; its evaluator by default)")
    ap.add_argument("--evaluator", help="the text-motion evaluator (default: STORE/evaluator.safetensors)")
    ap.add_argument("--phrasings", default=str(Path(__file__).parent / "phrasings" / "fresh-a.json"))
    ap.add_argument("--paper", help="the paper model's checkpoint (default: the bundled one)")
    ap.add_argument("--takes", type=int, default=10)
    ap.add_argument("--replications", type=int, default=20)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--json", help="write every figure here")
    args = ap.parse_args(argv)
    from kinetext.data.store import DatasetStore
    from kinetext.generation.generate import Generator
    from kinetext.generation.masked import MaskedGenerator

    torch.set_num_threads(args.threads)
    store = DatasetStore.open(args.data)
    path = Path(args.evaluator) if args.evaluator else Path(args.data) / "evaluator.safetensors"
    if not path.is_file():
        raise SystemExit(
            f"{path}: no evaluator; train one with `kinetext evaluate --train-evaluator --data {args.data}`"
        )
    evaluator = TextMotionEvaluator.load(path)
    paper = Generator.load(args.paper)
    masked = MaskedGenerator.load(args.masked, tokenizer=args.tokenizer, lengths=paper)
    phrasings = json.loads(Path(args.phrasings).read_text())
    rows = measure(masked, paper, store, evaluator, phrasings, args.takes, args.replications)
    print(table(rows))
    if args.json:
        out = {n: {k: (str(v) if k in ("Diversity", "MultiModality") else v) for k, v in r.items()}
               for n, r in rows.items()}  # fmt: skip
        Path(args.json).write_text(json.dumps(out, indent=1) + "\n")
    return rows


if __name__ == "__main__":
    main()
