"""Clause splitting against whole-sentence generation, measured with the evaluation tools on composed clips.

For every sequential / superimposed clip of a split: its first sentence is generated both ways with the clip's
length, from the clip's first pose and start (as `kinetext evaluate` does with --initial-pose gt); the paper's APE
and AVE tables (`kinetext.evaluation.metrics`) compare each to the ground truth (APE also on the pose in the
character's frame, `ape_local`, as protocol "paper" reports it), and, with a trained evaluator
(`kinetext.evaluation.evaluator`), the compositional scores rate each ground-truth segment of the generated motion
against its own sub-sentence (R-precision, own-clause accuracy).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

KINDS = ("sequential", "superimposed")


@dataclass
class Comparison:
    split: str
    items: int
    kinds: dict[str, int]
    ape: dict[str, dict[str, float]] = field(default_factory=dict)  # mode -> table row -> mm
    ave: dict[str, dict[str, float]] = field(default_factory=dict)
    ape_local: dict[str, dict[str, float]] = field(default_factory=dict)  # pose in the character's frame (mm)
    compositional: dict[str, dict] = field(default_factory=dict)  # mode -> score -> Estimate
    split_fraction: float = 0.0  # share of prompts the splitter actually split


def compare_split_whole(
    generator,
    store,
    split: str = "test",
    kinds: Sequence[str] = KINDS,
    max_items: int | None = None,
    seed: int = 0,
    batch_size: int = 32,
    evaluator=None,
    evaluator_words: Callable[[list[str]], list[np.ndarray]] | None = None,
    replications: int = 20,
) -> Comparison:
    from kinetext.evaluation import evaluator as ev
    from kinetext.evaluation.metrics import TRAJECTORY_ROW, ape_per_joint, ape_table, ave_table, table_rows
    from kinetext.evaluation.protocols import local_positions
    from kinetext.generation.clauses import split_clauses
    from kinetext.motion.representation import initial_state, to_features
    from kinetext.motion.resample import resample_positions

    ids = [i for i in store.split(split) if store.record(i).kind in kinds]
    if max_items is not None and len(ids) > max_items:
        ids = sorted(np.random.default_rng(seed).choice(ids, max_items, replace=False).tolist())
    if len(ids) < 2:
        raise ValueError(f"{store.path}: split {split!r} has {len(ids)} clips of kinds {list(kinds)}; need 2")
    records = [store.record(i) for i in ids]
    truth = [np.asarray(store.clip_positions(i), dtype=np.float32) for i in ids]
    if abs(store.fps - generator.fps) > 1e-6:
        truth = [resample_positions(p, store.fps, generator.fps) for p in truth]
    sentences = [r.sentences[0] for r in records]
    first = np.stack([to_features(p[:2])[0] for p in truth])
    starts = [initial_state(p) for p in truth]
    out = Comparison(split, len(ids), {k: sum(r.kind == k for r in records) for k in kinds})
    out.split_fraction = float(np.mean([not split_clauses(s).is_single for s in sentences]))
    segs = []
    if evaluator is not None and evaluator_words is not None:
        for g, r in enumerate(records):
            if r.kind == "sequential" and len(r.segments) >= 2:
                for s in r.segments:
                    a, b = int(s["start"]), int(s["end"])
                    if b - a >= ev.MIN_MOTION_FRAMES and s.get("sentence"):
                        segs.append((g, s["sentence"], a, b))
        seg_text = evaluator.embed_text(evaluator_words([s[1] for s in segs])) if len(segs) >= 2 else None
    for mode, do_split in (("split", True), ("whole", False)):
        gens = []
        for n in sorted({len(p) for p in truth}):  # one length per call: every motion has its clip's length
            idx = [k for k, p in enumerate(truth) if len(p) == n]
            res = generator.generate_batch(
                [sentences[k] for k in idx],
                frames=n,
                seed=seed,
                split=do_split,
                batch_size=batch_size,
                initial_poses=first[idx],
                starts=[starts[k] for k in idx],
            )
            gens += list(zip(idx, res, strict=True))
        pos = [r.positions for _, r in sorted(gens, key=lambda t: t[0])]
        out.ape[mode] = ape_table(truth, pos)
        out.ave[mode] = ave_table(truth, pos)
        local = [local_positions(to_features(p)) for p in (*truth, *pos)]
        joints = ape_per_joint(local[: len(truth)], local[len(truth) :])
        out.ape_local[mode] = table_rows(joints, out.ape[mode][TRAJECTORY_ROW])  # Trajectory: the global one
        if segs and seg_text is not None:
            seg_gen = evaluator.embed_positions([pos[g][a:b] for g, _, a, b in segs])
            groups = np.array([g for g, _, _, _ in segs])
            out.compositional[mode] = ev.compositional_scores(seg_text, seg_gen, groups, replications, seed)
    return out
