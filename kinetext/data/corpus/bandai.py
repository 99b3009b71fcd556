"""The Bandai-Namco text-motion corpus: labels from disk, clips measured and checked, sentences, compositions,
splits by source clip and the novel-combination test split.

`build_corpus(clips, seed, config) -> Corpus` is what `kinetext prepare --source bandai` calls; `clip_labels`,
`find_bvh_files` and `load_source_clips` read the unpacked dataset (docs/data-card.md describes the result).
"""

from __future__ import annotations

import itertools
import json
from collections import defaultdict
from pathlib import Path

import numpy as np

from kinetext.data.corpus import compose, rules, sentences
from kinetext.data.corpus.common import clip_parts, stable_hash
from kinetext.data.corpus.measure import ClipMeasurement, measure
from kinetext.data.corpus.types import Corpus, CorpusConfig, CorpusItem, ExcludedClip, SourceClip
from kinetext.data.splits import assign_splits

DATASET_DIR_PREFIX = "Bandai-Namco-Research-Motiondataset-"
SPLIT_NAMES = ("train", "val", "test")
# Stage numbers mixed into the seed, so that each stage draws from its own stream.
_STAGE = {"novel_style": 1, "novel_action": 2, "single": 3, "sequential": 4, "superimposed": 5, "extra": 6}


# ---- reading the dataset ----------------------------------------------------------------------------------------
def find_bvh_files(root: str | Path) -> list[Path]:
    """All BVH files of the unpacked datasets under `root` (the folder holding ...-Motiondataset-1 and -2), sorted."""
    root = Path(root)
    files = sorted(root.glob(f"{DATASET_DIR_PREFIX}*/data/*.bvh"))
    if not files:
        raise FileNotFoundError(f"{root}: no {DATASET_DIR_PREFIX}*/data/*.bvh files")
    return files


def _label_file(path: Path) -> list[str]:
    if not path.exists():
        raise FileNotFoundError(f"{path}: label file missing")
    lines = [ln.strip() for ln in path.read_text(encoding="utf-8").splitlines() if ln.strip()]
    return [ln.split("_", 1)[1] if ln.startswith("dataset-") and "_" in ln else ln for ln in lines]


def clip_labels(bvh_path: str | Path) -> dict[str, str]:
    """{"dataset", "content", "style"} of one BVH file, from its JSON (label ids) and the dataset's cfg files."""
    bvh_path = Path(bvh_path)
    folder = bvh_path.parent.parent
    if not folder.name.startswith(DATASET_DIR_PREFIX):
        raise ValueError(f"{bvh_path}: not inside a {DATASET_DIR_PREFIX}N/data folder")
    meta_path = bvh_path.with_suffix(".json")
    try:
        meta = json.loads(meta_path.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError) as e:
        raise ValueError(f"{meta_path}: cannot read the label file ({e})") from None
    out = {"dataset": folder.name[len(DATASET_DIR_PREFIX) :]}
    for key in ("content", "style"):
        names = _label_file(folder / "cfg" / f"{key}_label.txt")
        i = meta.get(key)
        if not isinstance(i, int) or not 0 <= i < len(names):
            raise ValueError(f"{meta_path}: field {key!r} = {i!r} is not an index into {len(names)} labels")
        out[key] = names[i]
    return out


def load_source_clips(root: str | Path, fps: float, limit_per_label: int | None = None) -> list[SourceClip]:
    """Read (and resample to `fps`) the Bandai BVH files under `root`; optionally only the first N files of each
    (dataset, content, style) label, for a quick subset."""
    from kinetext.io.bvh import read_bvh
    from kinetext.motion.resample import resample

    counts: dict[tuple[str, str, str], int] = defaultdict(int)
    clips = []
    for f in find_bvh_files(root):
        labels = clip_labels(f)
        key = (labels["dataset"], labels["content"], labels["style"])
        if limit_per_label is not None and counts[key] >= limit_per_label:
            continue
        counts[key] += 1
        clips.append(SourceClip(id=f.stem, source_file=str(f), motion=resample(read_bvh(f), fps), labels=labels))
    return clips


# ---- building the corpus ----------------------------------------------------------------------------------------
class _Kept:
    """A kept clip (or one part of a long one), with what its sentences need."""

    def __init__(self, clip: SourceClip, part_id: str, positions: np.ndarray, m: ClipMeasurement) -> None:
        self.clip = clip
        self.id = part_id
        self.positions = positions
        self.m = m
        self.content = clip.labels["content"]
        self.style = clip.labels["style"]
        self.motif = sentences.Motif(self.content, self.style, rules.direction_of(m), rules.moving_hand(m))


def _rng(seed: int, stage: str, *more: int) -> np.random.Generator:
    return np.random.default_rng([int(seed) & 0xFFFFFFFF, _STAGE[stage], *more])


def _choose_novel_style_pairs(
    kept: list[_Kept], n: int, min_clips: int, rng: np.random.Generator
) -> list[tuple[str, str]]:
    """(content, style) pairs held out of training: at most one per content and two per style, each with
    >= min_clips clips, and only where the content keeps >= 3 other styles and the style >= 3 other contents."""
    by_pair: dict[tuple[str, str], int] = defaultdict(int)
    for k in kept:
        by_pair[(k.content, k.style)] += 1
    styles_of: dict[str, set[str]] = defaultdict(set)
    contents_of: dict[str, set[str]] = defaultdict(set)
    for c, s in by_pair:
        styles_of[c].add(s)
        contents_of[s].add(c)
    candidates = sorted(p for p, cnt in by_pair.items() if cnt >= min_clips)
    order = rng.permutation(len(candidates))
    chosen: list[tuple[str, str]] = []
    used_c: set[str] = set()
    used_s: dict[str, int] = defaultdict(int)
    for i in order:
        c, s = candidates[i]
        if len(chosen) >= n:
            break
        if c in used_c or used_s[s] >= 2 or len(styles_of[c]) < 4 or len(contents_of[s]) - used_s[s] < 4:
            continue
        chosen.append((c, s))
        used_c.add(c)
        used_s[s] += 1
    return sorted(chosen)


def _composable(kept: list[_Kept], config: CorpusConfig) -> list[_Kept]:
    return [k for k in kept if k.m.seconds <= config.max_composition_clip_seconds and k.content in rules.KNOWN_CONTENTS]


def _choose_novel_action_pairs(
    by_split: dict[str, list[_Kept]], n: int, config: CorpusConfig, rng: np.random.Generator
) -> list[tuple[str, str]]:
    """Unordered (action, action) pairs no training composition may contain: both actions have >= 3 composable
    clips in train and in test; half of them (locomotion, hand action) pairs, so superimposition can test them."""

    def counts(split: str) -> dict[str, int]:
        c: dict[str, int] = defaultdict(int)
        for k in _composable(by_split[split], config):
            c[k.content] += 1
        return c

    tr, te = counts("train"), counts("test")
    ok = sorted(c for c in tr if tr[c] >= 3 and te.get(c, 0) >= 3)
    super_pairs = [(lo, hi) for lo in ok for hi in ok if lo in rules.LOCOMOTION and hi in rules.SUPERIMPOSABLE_HANDS]
    super_set = {frozenset(p) for p in super_pairs}
    other = [p for p in itertools.combinations(ok, 2) if frozenset(p) not in super_set]
    chosen: list[tuple[str, str]] = []
    used: set[str] = set()
    for pool, want in ((super_pairs, (n + 1) // 2), (other, n)):
        for i in rng.permutation(len(pool)):
            if len(chosen) >= want:
                break
            a, b = pool[i]
            if a in used or b in used:  # every action keeps most of its partners in training
                continue
            chosen.append((a, b))
            used.update((a, b))
    return chosen


def _pairs_of(contents: list[str]) -> set[frozenset[str]]:
    return {frozenset(p) for p in itertools.combinations(contents, 2) if p[0] != p[1]}


def _scaled(n: int, split: str, config: CorpusConfig) -> int:
    if not config.scale_compositions_by_split or split == "train":
        return n
    share = config.ratios[SPLIT_NAMES.index(split)] / config.ratios[0]
    return int(round(n * share))


def _single_items(kept: list[_Kept], split_of: dict[str, str], seed: int, config: CorpusConfig) -> list[CorpusItem]:
    items = []
    for k in kept:
        rng = _rng(seed, "single", stable_hash(k.id))
        split = split_of[k.clip.id]
        sents = sentences.single_sentences(k.motif, "train", config.phrasings_per_clip, rng)
        tests = (
            sentences.single_sentences(k.motif, "test", config.test_phrasings_per_clip, rng) if split != "train" else []
        )
        if config.extra_phrasings:  # their own stream: the draws above are those of a corpus without them
            more = _rng(seed, "extra", stable_hash(k.id))
            sents += [x for x in sentences.single_sentences(k.motif, sentences.EXTRA, config.extra_phrasings, more)
                      if x not in sents]  # fmt: skip
        items.append(
            CorpusItem(
                id=k.id,
                positions=k.positions,
                sentences=sents,
                test_sentences=tests,
                labels=dict(k.clip.labels),
                split=split,
                kind="single",
                synthesised=False,
                segments=[{"start": 0, "end": len(k.positions), "sentence": sents[0], "source_id": k.id}],
                source_ids=[k.id],
                source_file=k.clip.source_file,
            )
        )
    return items


def _sentence_sets(make, n: int, rng: np.random.Generator) -> list:
    out: list = []
    for _ in range(n * 4):
        if len(out) >= n:
            break
        s = make(rng)
        if s[0] not in [o[0] for o in out]:
            out.append(s)
    return out


def _sequential_items(
    pool: list[_Kept],
    split: str,
    n: int,
    novel: set[frozenset[str]],
    need_novel: bool,
    label: str,
    fps: float,
    config: CorpusConfig,
    rng: np.random.Generator,
) -> list[CorpusItem]:
    by_content: dict[str, list[_Kept]] = defaultdict(list)
    for k in _composable(pool, config):
        by_content[k.content].append(k)
    contents = sorted(c for c in by_content if by_content[c])
    if len(contents) < 2 or n <= 0:
        return []
    novel_list = sorted(tuple(sorted(p)) for p in novel if all(c in by_content for c in p))
    if need_novel and not novel_list:
        return []
    items: list[CorpusItem] = []
    for _ in range(n * 20):
        if len(items) >= n:
            break
        k = int(rng.integers(config.sequential_min_clips, config.sequential_max_clips + 1))
        if need_novel:
            a, b = novel_list[rng.integers(len(novel_list))]
            seq = [a, b] if rng.random() < 0.5 else [b, a]
            while len(seq) < k:
                extra = contents[rng.integers(len(contents))]
                if rng.random() < 0.5 and extra != seq[0]:
                    seq.insert(0, extra)
                elif extra != seq[-1]:
                    seq.append(extra)
        else:
            seq = []
            while len(seq) < k:
                c = contents[rng.integers(len(contents))]
                if not seq or c != seq[-1]:
                    seq.append(c)
            if _pairs_of(seq) & novel:
                continue
        parts = [by_content[c][rng.integers(len(by_content[c]))] for c in seq]
        if len({p.id for p in parts}) < len(parts):
            continue
        if sum(len(p.positions) for p in parts) > config.max_composed_seconds * fps:
            continue
        positions, bounds = compose.sequential([p.positions for p in parts], fps, config.transition_frames)
        motifs = [p.motif for p in parts]
        made = _sentence_sets(
            lambda r, ms=motifs: sentences.sequential_sentence(ms, "train", r), config.phrasings_per_clip, rng
        )
        tests = []
        if split != "train":
            made_t = _sentence_sets(
                lambda r, ms=motifs: sentences.sequential_sentence(ms, "test", r), config.test_phrasings_per_clip, rng
            )
            tests = [s for s, _ in made_t]
        segs = [
            {"start": int(s), "end": int(e), "sentence": seg, "source_id": p.id}
            for (s, e), seg, p in zip(bounds, made[0][1], parts, strict=True)
        ]
        styles = [p.style for p in parts]
        items.append(
            CorpusItem(
                id=f"seq_{label}_{len(items):05d}",
                positions=positions,
                sentences=[s for s, _ in made],
                test_sentences=tests,
                labels={
                    "content": ">".join(seq),
                    "style": styles[0] if len(set(styles)) == 1 else ">".join(styles),
                    "dataset": ">".join(p.clip.labels.get("dataset", "") for p in parts),
                },
                split=label,
                kind="sequential",
                synthesised=True,
                segments=segs,
                source_ids=[p.id for p in parts],
                source_file=";".join(p.clip.source_file for p in parts),
            )
        )
    return items


def _superimposed_items(
    pool: list[_Kept],
    split: str,
    n: int,
    novel: set[frozenset[str]],
    need_novel: bool,
    label: str,
    fps: float,
    config: CorpusConfig,
    rng: np.random.Generator,
) -> list[CorpusItem]:
    comp = _composable(pool, config)
    locos = [k for k in comp if k.content in rules.LOCOMOTION]
    hands = [k for k in comp if k.content in rules.SUPERIMPOSABLE_HANDS]
    if not locos or not hands or n <= 0:
        return []
    loco_contents = sorted({k.content for k in locos})
    hand_contents = sorted({k.content for k in hands})
    pairs = [(lo, hi) for lo in loco_contents for hi in hand_contents if (frozenset((lo, hi)) in novel) == need_novel]
    if not pairs:
        return []
    items: list[CorpusItem] = []
    for _ in range(n * 20):
        if len(items) >= n:
            break
        lo_c, hi_c = pairs[rng.integers(len(pairs))]
        lo_pool = [k for k in locos if k.content == lo_c]
        lo = lo_pool[rng.integers(len(lo_pool))]
        hi_pool = [k for k in hands if k.content == hi_c]
        same_style = [k for k in hi_pool if k.style == lo.style]
        hi_pool = same_style or hi_pool
        hi = hi_pool[rng.integers(len(hi_pool))]
        t = min(len(lo.positions), len(hi.positions))
        lo_m = measure(compose.center_crop(lo.positions, t), fps)
        hi_m = measure(compose.center_crop(hi.positions, t), fps)
        if rules.contradiction(lo_c, lo_m, config.min_seconds) or rules.contradiction(hi_c, hi_m, config.min_seconds):
            continue  # the cropped part no longer shows its label (e.g. a turn cut short)
        positions = compose.superimpose(lo.positions, hi.positions)
        lo_motif = sentences.Motif(lo_c, lo.style, rules.direction_of(lo_m), rules.moving_hand(lo_m))
        hi_motif = sentences.Motif(hi_c, hi.style, rules.direction_of(hi_m), rules.moving_hand(hi_m))

        def make(r, part, lm=lo_motif, hm=hi_motif):
            return (sentences.superimposed_sentence(lm, hm, part, r),)

        made = [s for (s,) in _sentence_sets(lambda r: make(r, "train"), config.phrasings_per_clip, rng)]
        tests = []
        if split != "train":
            tests = [s for (s,) in _sentence_sets(lambda r: make(r, "test"), config.test_phrasings_per_clip, rng)]
        items.append(
            CorpusItem(
                id=f"sup_{label}_{len(items):05d}",
                positions=positions,
                sentences=made,
                test_sentences=tests,
                labels={
                    "content": f"{lo_c}+{hi_c}",
                    "style": lo.style,
                    "lower_content": lo_c,
                    "upper_content": hi_c,
                    "upper_style": hi.style,
                    "dataset": f"{lo.clip.labels.get('dataset', '')}+{hi.clip.labels.get('dataset', '')}",
                },
                split=label,
                kind="superimposed",
                synthesised=True,
                segments=[
                    {"start": 0, "end": t, "sentence": made[0], "source_id": lo.id, "stream": "lower"},
                    {"start": 0, "end": t, "sentence": made[0], "source_id": hi.id, "stream": "upper"},
                ],
                source_ids=[lo.id, hi.id],
                source_file=f"{lo.clip.source_file};{hi.clip.source_file}",
            )
        )
    return items


def build_corpus(clips: list[SourceClip], seed: int, config: CorpusConfig | None = None) -> Corpus:
    """Measure, check, describe, split and compose. Deterministic for a seed (input order does not matter)."""
    config = config or CorpusConfig()
    if not clips:
        raise ValueError("build_corpus: no source clips")
    clips = sorted(clips, key=lambda c: c.id)
    ids = [c.id for c in clips]
    if len(set(ids)) != len(ids):
        dup = sorted({i for i in ids if ids.count(i) > 1})[:3]
        raise ValueError(f"build_corpus: duplicate source clip ids {dup}")
    fps = float(clips[0].motion.fps)
    for c in clips:
        if abs(c.motion.fps - fps) > 1e-6:
            raise ValueError(f"build_corpus: clip {c.id!r} is at {c.motion.fps} fps, the others at {fps}")

    excluded: list[ExcludedClip] = []
    kept: list[_Kept] = []
    for c in clips:
        if c.motion.frames < 2:
            excluded.append(ExcludedClip(c.id, c.source_file, f"too short: {c.motion.frames} frame(s)", {}))
            continue
        m = measure(c.motion.positions, fps)
        why = rules.contradiction(c.labels["content"], m, config.min_seconds)
        if why is None and c.labels["style"] not in sentences.STYLES:
            why = f"unknown style label {c.labels['style']!r}"
        if why is not None:
            excluded.append(ExcludedClip(c.id, c.source_file, why, m.as_dict()))
            continue
        parts = clip_parts(c.motion.positions, fps, config.max_clip_seconds)
        for i, p in enumerate(parts):
            part_id = c.id if len(parts) == 1 else f"{c.id}_part{i + 1}"
            kept.append(_Kept(c, part_id, p, m if len(parts) == 1 else measure(p, fps)))
    if not kept:
        raise ValueError(f"build_corpus: every one of the {len(clips)} clips was excluded")

    # Novel (action, style) pairs: all their clips go to test_novel; the rest is split 0.6/0.2/0.2 by source clip.
    style_pairs = _choose_novel_style_pairs(
        kept, config.n_novel_style_pairs, config.novel_style_min_clips, _rng(seed, "novel_style")
    )
    held = set(style_pairs)
    split_of: dict[str, str] = {}
    # Stratified by (dataset, content), so that a label with only a handful of clips still lands in training.
    groups: dict[tuple[str, str], set[str]] = defaultdict(set)
    for k in kept:
        if (k.content, k.style) not in held:
            groups[(k.clip.labels.get("dataset", ""), k.content)].add(k.clip.id)
    for key in sorted(groups):
        group_seed = (int(seed) * 1_000_003 + stable_hash("/".join(key))) & 0xFFFFFFFF
        split_of.update(assign_splits(sorted(groups[key]), group_seed, config.ratios, SPLIT_NAMES))
    for k in kept:
        if (k.content, k.style) in held:
            split_of[k.clip.id] = "test_novel"
    by_split: dict[str, list[_Kept]] = {
        s: [k for k in kept if split_of[k.clip.id] == s] for s in (*SPLIT_NAMES, "test_novel")
    }

    action_pairs = _choose_novel_action_pairs(by_split, config.n_novel_action_pairs, config, _rng(seed, "novel_action"))
    novel = {frozenset(p) for p in action_pairs}

    items = _single_items(kept, split_of, seed, config)
    for si, split in enumerate(SPLIT_NAMES):
        pool = by_split[split]
        items += _sequential_items(
            pool,
            split,
            _scaled(config.n_sequential, split, config),
            novel,
            False,
            split,
            fps,
            config,
            _rng(seed, "sequential", si),
        )
        items += _superimposed_items(
            pool,
            split,
            _scaled(config.n_superimposed, split, config),
            novel,
            False,
            split,
            fps,
            config,
            _rng(seed, "superimposed", si),
        )
    # Novel (action, action) compositions: built from test-split clips only, with a held-out pair.
    items += _sequential_items(
        by_split["test"],
        "test",
        config.n_test_novel_sequential,
        novel,
        True,
        "test_novel",
        fps,
        config,
        _rng(seed, "sequential", 9),
    )
    items += _superimposed_items(
        by_split["test"],
        "test",
        config.n_test_novel_superimposed,
        novel,
        True,
        "test_novel",
        fps,
        config,
        _rng(seed, "superimposed", 9),
    )
    split_ids = {s: sorted({k.clip.id for k in by_split[s]}) for s in (*SPLIT_NAMES, "test_novel")}
    return Corpus(
        items=items,
        excluded=excluded,
        seed=seed,
        fps=fps,
        split_ids=split_ids,
        novel_pairs={"action_action": [list(p) for p in action_pairs], "action_style": [list(p) for p in style_pairs]},
    )
