"""The objects that cross the corpus boundary: source clips in, corpus items (plus exclusions) out.

`kinetext.data.prepare` builds `SourceClip`s (motion already at the store fps) and calls
`kinetext.data.corpus.bandai.build_corpus(clips, seed, config) -> Corpus`; a `Corpus` iterates like the list of
its `CorpusItem`s and also carries `excluded` (clips not kept, with the reason and the measurement behind it).
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field

import numpy as np

from kinetext.motion.types import Motion
from kinetext.skeleton import NUM_JOINTS

SPLITS: tuple[str, ...] = ("train", "val", "test", "test_novel", "test_kitml")
KINDS: tuple[str, ...] = ("single", "sequential", "superimposed")


@dataclass
class SourceClip:
    """One captured clip at the store fps. `labels` holds at least "content" and "style" (label names, not ids)."""

    id: str
    source_file: str
    motion: Motion
    labels: dict[str, str]

    def __post_init__(self) -> None:
        for key in ("content", "style"):
            if key not in self.labels:
                raise ValueError(f"source clip {self.id!r}: labels lack {key!r} (got {sorted(self.labels)})")


@dataclass(frozen=True)
class CorpusConfig:
    """Seed-independent sizes and rules of the corpus. Composition counts are for train; val and test get their
    split's share of it (see scale_compositions_by_split); the test_novel counts are absolute."""

    # Single clips: sentences per clip (drawn from the training phrasings) and held-out test phrasings per clip.
    phrasings_per_clip: int = 6
    test_phrasings_per_clip: int = 3
    # kinetext's (0 = off, the corpus as before): this many more training sentences per single template clip, from
    # the extra verb-phrase bank (`sentences.EXTRA_VERB_PHRASES`), drawn from their own seeded stream so the other
    # sentences, the held-out phrasings and the splits stay as they are
    extra_phrasings: int = 0
    # Sequential compositions (2-3 clips one after another); 0 disables them.
    n_sequential: int = 400
    sequential_min_clips: int = 2
    sequential_max_clips: int = 3
    transition_frames: int = 5  # local-pose blend at each seam, in store frames (0.4 s at 12.5 Hz)
    # Superimposed compositions (hand action's upper body over a locomotion clip's lower body); 0 disables them.
    n_superimposed: int = 300
    # Novel-combination test split: how many (action, action) and (action, style) pairs never occur in training.
    n_novel_action_pairs: int = 4
    n_novel_style_pairs: int = 6
    novel_style_min_clips: int = 5  # a held-out (action, style) pair has at least this many clips
    n_test_novel_sequential: int = 120  # sequential compositions that use a held-out (action, action) pair
    n_test_novel_superimposed: int = 60  # superimposed compositions of a held-out (locomotion, hand) pair
    # Only clips up to this long go into compositions, and a composition is at most this long.
    max_composition_clip_seconds: float = 10.0
    max_composed_seconds: float = 24.0
    # Split ratios by source clip (train, val, test), the paper's 0.6 / 0.2 / 0.2.
    ratios: tuple[float, float, float] = (0.6, 0.2, 0.2)
    # Sizes are scaled by the split's share: a split gets round(n * ratio / ratios[0]) compositions (train: n).
    scale_compositions_by_split: bool = True
    # Exclusion thresholds (see docs/data-card.md for the measurements they come from).
    min_seconds: float = 1.0
    # Longer clips (the 63 s dance) are cut into equal consecutive parts no longer than this.
    max_clip_seconds: float = 20.0

    def __post_init__(self) -> None:
        if self.sequential_min_clips < 2 or self.sequential_max_clips < self.sequential_min_clips:
            raise ValueError(
                f"CorpusConfig: need 2 <= sequential_min_clips <= sequential_max_clips, got "
                f"{self.sequential_min_clips}, {self.sequential_max_clips}"
            )
        if len(self.ratios) != 3 or abs(sum(self.ratios) - 1.0) > 1e-6 or min(self.ratios) <= 0:
            raise ValueError(f"CorpusConfig: ratios must be three positive numbers summing to 1, got {self.ratios}")
        for name in ("phrasings_per_clip", "test_phrasings_per_clip", "transition_frames", "extra_phrasings"):
            if getattr(self, name) < 0:
                raise ValueError(f"CorpusConfig: {name} must be >= 0, got {getattr(self, name)}")
        if self.phrasings_per_clip < 1:
            raise ValueError("CorpusConfig: phrasings_per_clip must be >= 1")


@dataclass
class CorpusItem:
    """One motion of the corpus, ready for the store (fields mirror design.md section 3's ClipRecord)."""

    id: str
    positions: np.ndarray  # (T, 21, 3) float32, global mm, y-up
    sentences: list[str]
    test_sentences: list[str]
    labels: dict[str, str]
    split: str
    kind: str
    synthesised: bool
    segments: list[dict]  # [{"start": int, "end": int (exclusive), "sentence": str}] in item frames
    source_ids: list[str]
    source_file: str = ""

    def __post_init__(self) -> None:
        self.positions = np.asarray(self.positions, dtype=np.float32)
        if self.positions.ndim != 3 or self.positions.shape[1:] != (NUM_JOINTS, 3):
            shape = self.positions.shape
            raise ValueError(f"corpus item {self.id!r}: positions must be (T, {NUM_JOINTS}, 3), got {shape}")
        if self.split not in SPLITS:
            raise ValueError(f"corpus item {self.id!r}: split must be one of {SPLITS}, got {self.split!r}")
        if self.kind not in KINDS:
            raise ValueError(f"corpus item {self.id!r}: kind must be one of {KINDS}, got {self.kind!r}")

    @property
    def frames(self) -> int:
        return int(self.positions.shape[0])


@dataclass(frozen=True)
class ExcludedClip:
    """A source clip that was not kept: why, and the measured numbers that decided it."""

    id: str
    source_file: str
    reason: str
    measurements: dict[str, float] = field(default_factory=dict)


@dataclass
class Corpus:
    """build_corpus's result: the items (iterate / index / len like a list) plus the excluded clips."""

    items: list[CorpusItem]
    excluded: list[ExcludedClip]
    seed: int
    fps: float
    # source-clip ids per split (train/val/test/test_novel)
    split_ids: dict[str, list[str]] = field(default_factory=dict)
    # the held-out pairs: {"action_action": [[a, b], ...], "action_style": [[content, style], ...]}
    novel_pairs: dict[str, list[list[str]]] = field(default_factory=dict)

    def __iter__(self) -> Iterator[CorpusItem]:
        return iter(self.items)

    def __len__(self) -> int:
        return len(self.items)

    def __getitem__(self, i: int) -> CorpusItem:
        return self.items[i]
