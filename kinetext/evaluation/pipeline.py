"""Evaluation of checkpoints on a store split: the same seeded test items for every model, generation, tables.

For each test item (a clip and one of its sentences) a model generates as many frames as the ground truth has,
starting from the ground truth's first pose (as the official code does; `initial_pose="default"` uses the
model's documented default pose instead) and integrating its trajectory from the ground truth's start position
and heading, so that APE compares like with like. Pose codes come from the ground-truth motion, sentence codes
from the sentence (CEE/SEE); the evaluator embeds sentences, ground-truth and generated motions.

Every motion is generated on the user's road, `Generator.run` (`kinetext.generation.road`), with requests: an
evaluation Generator (`evaluation_generator`) reads every sentence whole and as written and keeps the positions
as the model predicts them (`fit=None`); the fitted rows are its own body fit (`fit_body`).

A method is a checkpoint of the paper's family (a `ModelBundle`: generated through `evaluation_generator`) or a
loaded `MotionGenerator` of a family that starts from its own pose (the token family, `MaskedGenerator`, loaded
with `fit=None`, `lexicon=False`; `takes_initial_pose` is False for it). Such a family is evaluated from its own
start whatever `initial_pose` says (as the field evaluates its masked models), on every protocol (each window of
ghosh2021-code a fresh take), its trajectory from the ground truth's start position and heading; it has no codes
(CEE/SEE "n/a"); its take of every item is seed `cfg.seed`, MultiModality's S takes seeds `cfg.seed + 1` ..
`cfg.seed + S`. A family with a longest decode (`max_frames`) crops every item, for every method, to that many
frames (`SplitResult.notes` says so).
"""

from __future__ import annotations

import os
import platform
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime

import numpy as np
import torch

from kinetext.evaluation import plausibility, protocols, report
from kinetext.evaluation.evaluator import scores
from kinetext.evaluation.evaluator.model import MIN_MOTION_FRAMES, TextMotionEvaluator
from kinetext.evaluation.report import Estimate
from kinetext.generation.generate import Generator
from kinetext.generation.request import GenerationRequest, Start
from kinetext.generation.road import MotionGenerator
from kinetext.motion.representation import FEATURE_DIM, initial_state

OWN_START_NOTE = (
    "{names}: from {their} own start pose (the family takes no initial pose; `--initial-pose` applies to the paper "
    "family only), {their} trajectory from the ground truth's start position and heading; no continuous codes "
    "(CEE/SEE n/a); take seed {seed} of every item{mm}."
)

SENTENCE_CHOICES = ("one", "all", "held-out")
INITIAL_POSES = ("gt", "default")
DISPLAY_NAMES = {"ours": "Ours", "jl2p": "JL2P", "lin": "Lin et al."}
ABLATION_NAMES = {
    "wo-bert": "w/o BERT",
    "wo-bert-sized": "w/o BERT (sized)",
    "wo-jt": "w/o JT",
    "wo-2st": "w/o 2-St",
    "wo-lo": "w/o Lo",
}
GROUND_TRUTH = "Ground truth"
FITTED_SUFFIX = "(fitted: rigid body, planted feet)"


@dataclass
class EvalItem:
    """One test datum: a clip, one of its sentences, its ground truth."""

    clip: int
    clip_id: str
    sentence: str
    positions: np.ndarray  # (T, 21, 3) mm
    features: np.ndarray  # (T, 64) raw
    kind: str
    segments: list[dict] = field(default_factory=list)


def select_items(
    store, split: str, sentences: str = "one", seed: int = 0, max_items: int | None = None, source: str | None = None
) -> list[EvalItem]:
    """The test items of a split, the same for every model given (store, split, sentences, seed, max_items,
    source). `source`: only the clips of that dataset of a several-source store ("cmu": KIT-ML's human-written
    sentences; "bandai")."""
    if sentences not in SENTENCE_CHOICES:
        raise ValueError(f"sentences must be one of {SENTENCE_CHOICES}, got {sentences!r}")
    rng = np.random.default_rng(seed)
    items = []
    for i in store.split(split):
        rec = store.record(i)
        if source is not None and rec.source != source:
            continue
        if sentences == "all":
            chosen = list(rec.sentences)
        else:
            pool = rec.test_sentences if sentences == "held-out" else rec.sentences
            if not pool:
                raise ValueError(f"{store.path}: clip {rec.id!r} has no {'held-out ' * (sentences != 'one')}sentences")
            chosen = [pool[int(rng.integers(len(pool)))]]
        pos = np.asarray(store.clip_positions(i), dtype=np.float32)
        feats = np.asarray(store.clip_features(i), dtype=np.float32)
        for s in chosen:
            items.append(EvalItem(i, rec.id, s, pos, feats, rec.kind, list(rec.segments)))
    if max_items is not None and len(items) > max_items:
        keep = np.sort(np.random.default_rng(seed + 1).choice(len(items), max_items, replace=False))
        items = [items[k] for k in keep]
    return items


def evaluation_generator(checkpoint, words: Callable[[list[str]], list[np.ndarray]]) -> Generator:
    """The Generator every protocol generates with: the checkpoint with `words` (the evaluation's word features),
    positions as the model predicts them (`fit=None`; the fitted rows through `Generator.fit_body`), every
    sentence read as written (`lexicon=False`)."""
    return Generator(checkpoint, words=words, fit=None, lexicon=False)


def takes_initial_pose(generator: MotionGenerator) -> bool:
    """Whether a generator starts where it is told (the paper's family, `Generator`); any other family (the token
    family, `MaskedGenerator`) starts from its own pose and refuses an initial pose."""
    return isinstance(generator, Generator)


def method_generator(method, words: Callable[[list[str]], list[np.ndarray]] | None) -> MotionGenerator:
    """The generator a method is evaluated with: a loaded `MotionGenerator` as it is (the caller loaded it with
    `fit=None`, `lexicon=False`), a paper-family checkpoint through `evaluation_generator`."""
    if isinstance(method, MotionGenerator):
        return method
    return evaluation_generator(method, words)


def crop_item(item: EvalItem, frames: int) -> EvalItem:
    """`item` with its first `frames` frames only (its segments cut at the end)."""
    if len(item.positions) <= frames:
        return item
    segs = [{**g, "end": min(int(g["end"]), frames)} for g in item.segments if int(g["start"]) < frames]
    return EvalItem(item.clip, item.clip_id, item.sentence, item.positions[:frames], item.features[:frames],
                    item.kind, segs)  # fmt: skip


def method_name(checkpoint) -> str:
    """ "Ours", "w/o JT", ..., "JL2P", "Lin et al." from a checkpoint's kind and ablation."""
    ablation = getattr(checkpoint.config, "ablation", None)
    if ablation:
        return ABLATION_NAMES.get(ablation, f"{checkpoint.kind} ({ablation})")
    return DISPLAY_NAMES.get(checkpoint.kind, checkpoint.kind)


def _codes(codes) -> np.ndarray | None:
    if codes is None:
        return None
    if isinstance(codes, torch.Tensor):
        codes = (codes,)
    return torch.cat([c.reshape(c.shape[0], -1) for c in codes], dim=-1).double().cpu().numpy()


def generate_items(
    generator: MotionGenerator,
    sentences: Sequence[str],
    lengths: Sequence[int],
    initial_poses: np.ndarray | None,
    starts: Sequence[Start],
    batch: int = 32,
    tick: Callable[[int], None] | None = None,
    seeds: Sequence[int] | None = None,
) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Generate one motion per (sentence, length, raw initial pose, start state) -> (positions, raw features), as
    `generator` outputs them (an evaluation Generator: `fit=None`, `lexicon=False`), each sentence whole.
    `initial_poses` None: each model's own start. `seeds`: each request's seed (default: the request's default, 0).
    Batching is the Generator's (`Generator.run`)."""
    requests = [
        GenerationRequest(
            s,
            frames=int(n),
            initial_pose=None if initial_poses is None else initial_poses[i],
            start=starts[i],
            split=False,
            lexicon=False,
            **({} if seeds is None else {"seed": int(seeds[i])}),
        )
        for i, (s, n) in enumerate(zip(sentences, lengths, strict=True))
    ]
    gens = generator.run(requests, batch_size=batch, on_batch=tick)
    return [g.positions for g in gens], [g.features for g in gens]


def generate_windows(
    generator: MotionGenerator,
    sentences: Sequence[str],
    n_windows: Sequence[int],
    first_poses: np.ndarray | None,
    window: int = protocols.CODE_WINDOW,
    batch: int = 32,
    seed: int = 0,
) -> list[np.ndarray]:
    """The official evaluation's decoding (eval_APE.py's loop): per sequence, `n_windows[i]` windows of `window`
    frames, each a fresh decode (a fresh hidden state from the sentence): a request started from the ground
    truth's first frame (window 0, `first_poses[i]`, raw) or the previous window's last generated frame (raw).
    `first_poses` None (a family that starts from its own pose): window k of every sequence is a fresh take from
    its own start, seed `seed + k`.

    -> raw features (n_windows[i] * window, 64) per sequence ((0, 64) for a sequence without a whole window)."""
    own = first_poses is None
    start = [None] * len(sentences) if own else [np.asarray(p, dtype=np.float32) for p in first_poses]  # raw (64,)
    pieces: list[list[np.ndarray]] = [[] for _ in sentences]
    for k in range(max((int(n) for n in n_windows), default=0)):
        active = [i for i, n in enumerate(n_windows) if int(n) > k]
        requests = [
            GenerationRequest(
                sentences[i],
                frames=window,
                initial_pose=start[i],
                split=False,
                lexicon=False,
                **({"seed": seed + k} if own else {}),
            )  # fmt: skip
            for i in active
        ]
        for i, g in zip(active, generator.run(requests, batch_size=batch), strict=True):
            pieces[i].append(g.features)
            if not own:
                start[i] = g.features[-1]  # the next window starts from this window's last frame
    return [np.concatenate(p) if p else np.zeros((0, FEATURE_DIM), np.float32) for p in pieces]


@torch.no_grad()
def encode_window_codes(checkpoint, words, items: Sequence[EvalItem], window: int = protocols.CODE_WINDOW):
    """eval_CEE_SEE.py's codes: one row per whole window of each item's ground truth -> (sentence codes, pose codes
    of the window) as (W, M) arrays (the sentence code repeated per window), or (None, None) without codes."""
    from kinetext.data.batches import pad_batch

    model = checkpoint.model
    zs, zp = [], []
    for it in items:
        n = protocols.code_windows(len(it.features), window)
        if n == 0:
            continue
        x = ((it.features[: n * window] - checkpoint.normalisation.mean) / checkpoint.normalisation.std).astype(
            np.float32
        )
        w = np.asarray(words([it.sentence])[0], np.float32)
        b = pad_batch(list(x.reshape(n, window, -1)), [w] * n)
        cs = _codes(model.encode_text(b.words, b.word_lengths))
        cp = _codes(model.encode_pose(b.features, b.mask))
        if cs is None or cp is None:
            return None, None
        zs.append(cs)
        zp.append(cp)
    if not zs:
        return None, None
    return np.concatenate(zs), np.concatenate(zp)


@torch.no_grad()
def encode_codes(checkpoint, words, items: Sequence[EvalItem], batch: int = 32):
    """(sentence codes, pose codes) as (N, M) arrays, or (None, None) for a model without codes."""
    from kinetext.data.batches import pad_batch

    model = checkpoint.model
    zs, zp = [], []
    for s in range(0, len(items), batch):
        part = items[s : s + batch]
        motions = [
            ((it.features - checkpoint.normalisation.mean) / checkpoint.normalisation.std).astype(np.float32)
            for it in part
        ]
        b = pad_batch(motions, [np.asarray(w, np.float32) for w in words([it.sentence for it in part])])
        cs = _codes(model.encode_text(b.words, b.word_lengths))
        cp = _codes(model.encode_pose(b.features, b.mask))
        if cs is None or cp is None:
            return None, None
        zs.append(cs)
        zp.append(cp)
    return np.concatenate(zs), np.concatenate(zp)


@dataclass
class SplitResult:
    """Everything measured on one split."""

    split: str
    items: int
    paper: dict[str, protocols.PaperMetrics]
    modern: dict[str, dict[str, Estimate]] = field(default_factory=dict)
    compositional: dict[str, dict[str, Estimate]] = field(default_factory=dict)
    segments: int = 0
    plausibility: dict[str, dict[str, float]] = field(default_factory=dict)  # evaluation.plausibility.summarise
    notes: list[str] = field(default_factory=list)  # how some methods were evaluated (every table of the split)

    def to_dict(self) -> dict:
        extra = {"notes": self.notes} if self.notes else {}
        return {
            "split": self.split,
            "items": self.items,
            "segments": self.segments,
            "paper": {k: v.to_dict() for k, v in self.paper.items()},
            "modern": {m: {k: e.to_dict() for k, e in v.items()} for m, v in self.modern.items()},
            "compositional": {m: {k: e.to_dict() for k, e in v.items()} for m, v in self.compositional.items()},
            "plausibility": self.plausibility,
            **extra,
        }


def _segments(items: Sequence[EvalItem]) -> list[scores.Segment]:
    segs = []
    for g, it in enumerate(items):
        if it.kind != "sequential" or len(it.segments) < 2:
            continue
        for seg in it.segments:
            a, b = int(seg["start"]), int(seg["end"])
            if b - a >= MIN_MOTION_FRAMES and seg.get("sentence"):
                segs.append(scores.Segment(g, seg["sentence"], a, b))
    return segs


@dataclass
class EvaluationConfig:
    protocol: str = "paper"
    sentences: str = "one"
    initial_pose: str = "gt"
    seed: int = 0
    max_items: int | None = None
    replications: int = 20
    mm_texts: int = 100
    mm_samples: int = 10
    batch: int = 32
    code_window: int = protocols.CODE_WINDOW  # protocol ghosh2021-code: the official `time = 64`
    source: str | None = None  # only the clips of one dataset of the store (select_items)


def evaluate_split(
    store,
    split: str,
    checkpoints: dict[str, object],
    model_words: dict[str, Callable[[list[str]], list[np.ndarray]]],
    cfg: EvaluationConfig,
    evaluator: TextMotionEvaluator | None = None,
    evaluator_words: Callable[[list[str]], list[np.ndarray]] | None = None,
    progress: bool = True,
    log: Callable[[str], None] = print,
) -> SplitResult:
    """Evaluate every checkpoint on the same items of one split."""
    if cfg.protocol not in protocols.PROTOCOLS:
        raise ValueError(f"unknown protocol {cfg.protocol!r} (known: {', '.join(protocols.PROTOCOLS)})")
    if cfg.initial_pose not in INITIAL_POSES:
        raise ValueError(f"initial_pose must be one of {INITIAL_POSES}, got {cfg.initial_pose!r}")
    items = select_items(store, split, cfg.sentences, cfg.seed, cfg.max_items, cfg.source)
    if len(items) < 2:
        of = f" of source {cfg.source!r}" if cfg.source else ""
        raise ValueError(f"{store.path}: split {split!r} has {len(items)} items{of}; need at least 2 to evaluate")
    notes = []
    own = [n for n, m in checkpoints.items() if isinstance(m, MotionGenerator) and not takes_initial_pose(m)]
    longest = {n: int(m.max_frames) for n, m in checkpoints.items() if getattr(m, "max_frames", None)}
    if own:
        with_mm = evaluator is not None and evaluator_words is not None and cfg.mm_samples > 1
        mm = f"; MultiModality's takes seeds {cfg.seed + 1}..{cfg.seed + cfg.mm_samples}" if with_mm else ""
        their = "its" if len(own) == 1 else "their"
        notes.append(OWN_START_NOTE.format(names=", ".join(own), their=their, seed=cfg.seed, mm=mm))
        if cfg.protocol == "ghosh2021-code":
            notes.append(
                f"{', '.join(own)}: each window a fresh take from {their} own start, window k seed {cfg.seed} + k "
                "(nothing passes from one window to the next)."
            )
    if longest:
        who = min(longest, key=longest.get)
        limit = longest[who]
        if cfg.protocol == "ghosh2021-code" and cfg.code_window > limit:
            raise ValueError(
                f"--code-window {cfg.code_window}: longer than {limit} frames, the longest motion {who} decodes at "
                f"once; choose --code-window <= {limit}"
            )
        cropped = sum(len(it.positions) > limit for it in items)
        if cropped:
            items = [crop_item(it, limit) for it in items]
            notes.append(
                f"{cropped} of {len(items)} items longer than {limit} frames ({limit / store.fps:.1f} s, the longest "
                f"motion {who} decodes at once) are cut to their first {limit} frames, for every method and the "
                "ground truth."
            )
    gt_pos = [it.positions for it in items]
    starts = [initial_state(p) for p in gt_pos]
    lengths = [len(p) for p in gt_pos]
    sentences = [it.sentence for it in items]
    segs = _segments(items)

    # MultiModality: the same texts and the same S start poses (first frames of training clips) for every model
    mrng = np.random.default_rng(cfg.seed + 2)
    mm_idx = (
        np.sort(mrng.choice(len(items), min(cfg.mm_texts, len(items)), replace=False)) if cfg.mm_samples > 1 else []
    )
    train = store.split("train") or store.split(split)
    mm_starts = (
        [int(i) for i in mrng.choice(train, cfg.mm_samples, replace=len(train) < cfg.mm_samples)] if len(mm_idx) else []
    )

    result = SplitResult(split, len(items), {}, segments=len(segs), notes=notes)
    result.plausibility[GROUND_TRUTH] = plausibility.summarise(gt_pos, store.fps)
    emb = seg_text = None
    groups = np.array([s.group for s in segs])
    if evaluator is not None and evaluator_words is not None:
        # the reference row: sentences against their own ground-truth motions
        emb = (
            evaluator.embed_text(evaluator_words(sentences)),
            evaluator.embed_features([it.features for it in items]),
        )
        result.modern[GROUND_TRUTH] = scores.modern_metrics(emb[0], emb[1], emb[1], None, cfg.replications, cfg.seed)
        if len(segs) >= 2:
            seg_text = evaluator.embed_text(evaluator_words([s.sentence for s in segs]))
            seg_gt = evaluator.embed_features([items[s.group].features[s.start : s.end] for s in segs])
            result.compositional[GROUND_TRUTH] = scores.compositional_scores(
                seg_text, seg_gt, groups, cfg.replications, cfg.seed
            )

    total = len(checkpoints) * (len(items) + (len(mm_idx) * len(mm_starts) if emb is not None else 0))
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=total, desc=f"evaluate {split}", unit="motion", file=sys.stderr)
    tick = bar.update if bar is not None else None
    try:
        for name, ckpt in checkpoints.items():
            torch.manual_seed(cfg.seed)
            words = model_words.get(name)
            gen = method_generator(ckpt, words)
            told = takes_initial_pose(gen)  # False: the family starts from its own pose, with a seed per take
            seeds = None if told else [cfg.seed] * len(items)
            init = np.stack([it.features[0] for it in items]) if cfg.initial_pose == "gt" and told else None
            if init is None:
                pos, feats = _generate_default(gen, sentences, lengths, starts, cfg.batch, tick, seeds)
            else:
                pos, feats = generate_items(gen, sentences, lengths, init, starts, cfg.batch, tick)
            result.plausibility[name] = plausibility.summarise(pos, store.fps)
            result.plausibility[f"{name} {FITTED_SUFFIX}"] = plausibility.summarise(_fitted(gen, pos), store.fps)
            zs, zp = encode_codes(ckpt, words, items, cfg.batch) if told else (None, None)
            if cfg.protocol == "paper":
                result.paper[name] = protocols.paper_protocol(gt_pos, pos, zs, zp, [it.features for it in items], feats)
            else:  # the official code's loop: whole windows, decoding restarted per window, codes per window
                w = cfg.code_window
                n_win = [protocols.code_windows(len(it.features), w) for it in items]
                first = np.stack([it.features[0] for it in items]) if told else None
                gen_w = generate_windows(gen, sentences, n_win, first, w, cfg.batch, cfg.seed)
                gt_n = [store.normalise(it.features[: n * w]) for it, n in zip(items, n_win, strict=True)]
                gen_n = [store.normalise(f) for f in gen_w]
                zs_w, zp_w = encode_window_codes(ckpt, words, items, w) if told else (None, None)
                result.paper[name] = protocols.ghosh2021_code_protocol(gt_n, gen_n, zs_w, zp_w, w)
            if emb is None:
                continue
            gen_emb = evaluator.embed_positions(pos)
            mm_groups = None
            if len(mm_idx):
                mm_emb = []
                for take, j in enumerate(mm_starts):  # the paper family: S start poses; any other: S seeds
                    first = np.asarray(store.clip_features(j)[0], dtype=np.float32)
                    init_mm = np.repeat(first[None], len(mm_idx), axis=0) if told else None
                    p_mm, _ = generate_items(
                        gen,
                        [sentences[i] for i in mm_idx],
                        [lengths[i] for i in mm_idx],
                        init_mm,
                        [starts[i] for i in mm_idx],
                        cfg.batch,
                        tick,
                        None if told else [cfg.seed + 1 + take] * len(mm_idx),
                    )
                    mm_emb.append(evaluator.embed_positions(p_mm))
                mm_groups = np.stack(mm_emb, axis=1)  # (M, S, D)
            result.modern[name] = scores.modern_metrics(emb[0], emb[1], gen_emb, mm_groups, cfg.replications, cfg.seed)
            if seg_text is not None:
                seg_gen = evaluator.embed_positions([pos[s.group][s.start : s.end] for s in segs])
                result.compositional[name] = scores.compositional_scores(
                    seg_text, seg_gen, groups, cfg.replications, cfg.seed
                )
    finally:
        if bar is not None:
            bar.close()
    return result


def _fitted(generator: MotionGenerator, positions: Sequence[np.ndarray]) -> list[np.ndarray]:
    """The motions as generation outputs them: fitted to the checkpoint's rigid body, feet planted."""
    return [generator.fit_body(p) for p in positions]


def _generate_default(generator: MotionGenerator, sentences, lengths, starts, batch, tick, seeds=None):
    """Generation from the model's own start: the pose predicted from the sentence by a model with a start-pose
    head, else its default initial pose (a family that starts from its own pose: its own, seed per take)."""
    return generate_items(generator, sentences, lengths, None, starts, batch, tick, seeds)


def machine_description() -> str:
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as fh:
            names = [line.split(":", 1)[1].strip() for line in fh if line.startswith("model name")]
        if names:
            cpu = names[0]
    except OSError:
        pass
    gpu = torch.cuda.get_device_name(0) if torch.cuda.is_available() else "no GPU"
    return (
        f"{platform.node()}: {cpu}, {os.cpu_count()} cores, {gpu}; Python {platform.python_version()}, "
        f"torch {torch.__version__}, {platform.system()} {platform.release()}"
    )


def report_tables(results: Sequence[SplitResult], protocol: str, evaluator_note: str | None) -> list[report.Table]:
    """Every table of every split, in the order of the report."""
    tables: list[report.Table] = []
    for r in results:
        suffix = "" if r.split == "test" else f" — split {r.split}"
        for k, t in enumerate(report.paper_tables(r.paper)):
            t.name = f"{r.split}_{t.name}"
            t.title += f"{suffix} ({r.items} items)"
            if k == 0:  # how some methods were evaluated: once per split, under its first table
                t.notes = [*t.notes, *r.notes]
            tables.append(t)
        if r.modern:
            cols = [*scores.MODERN_COLUMNS, "MultiModality"]
            tables.append(
                report.estimate_table(
                    f"{r.split}_modern",
                    f"Text–motion metrics (mean ± 95 % CI){suffix} ({r.items} items)",
                    r.modern,
                    cols,
                    notes=[scores.NOT_COMPARABLE, *([evaluator_note] if evaluator_note else []), *r.notes],
                )
            )
        if r.plausibility:
            tables.append(
                plausibility.plausibility_table(
                    f"{r.split}_plausibility",
                    f"Physical plausibility{suffix} ({r.items} items)",
                    r.plausibility,
                    notes=[plausibility.TABLE_NOTE],
                )
            )
        if r.compositional:
            tables.append(
                report.estimate_table(
                    f"{r.split}_compositional",
                    f"Compositional scores: each segment of a sequential composition against its own sub-sentence"
                    f"{suffix} ({r.segments} segments)",
                    r.compositional,
                    list(scores.COMPOSITIONAL_COLUMNS),
                    notes=[
                        "Own-clause acc.: the segment is nearer its own sub-sentence than the composition's others."
                    ],
                )
            )
    return tables


def header_lines(
    command: str, store_path: str, protocol: str, cfg: EvaluationConfig, extra: Sequence[str]
) -> list[str]:
    now = datetime.now(UTC).strftime("%Y-%m-%d %H:%M UTC")
    return [
        f"- command: `{command}`",
        f"- date: {now}",
        f"- machine: {machine_description()}",
        f"- store: {store_path}; protocol: {protocol}; sentences: {cfg.sentences}; initial pose: {cfg.initial_pose}; "
        f"seed: {cfg.seed}; replications: {cfg.replications}"
        + (f"; source: {cfg.source} clips only" if cfg.source else ""),
        *extra,
    ]
