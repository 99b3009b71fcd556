"""kinetext's generative family on the road to positions: a masked token generator (kinetext.models.masked) and its
motion tokenizer (kinetext.models.rvq) turned into `Generation`s, as `Generator` turns the paper's model.

`MaskedGenerator.generate_batch` takes the arguments `Generator.generate_batch` takes, so the benchmarks
(`kinetext.evaluation.fidelity`, experiments/fresh_fidelity.py) score it unchanged. A take of a sentence:

- Words: with a training vocabulary (`training_vocabulary`), words the generator never saw are read as their
  WordNet relatives (`kinetext.text.lexicon`, as `Generator` does; `Generation.rewrites` lists them).
- Clauses: the clause splitter's plan (`generation.clauses`), lengths per segment as the paper model's `Generator`
  shares them (its length model; by default the bundled one). Segment k > 0 is decoded with its first `overlap`
  tokens known (inpainted, `TokenGenerator.sample(known=...)`): the last `overlap` tokens of segment k-1, every
  layer. Its decoded features are aligned on them and cut where segment k-1 ends, so segment k starts from where
  k-1 stopped; the features of all segments are concatenated and the trajectory integrated once.
- "A while B" (a superimposed pair): both clauses are decoded (same length, same known prefix), and the arm
  channels come from the upper clause, the trunk (root height, trajectory) and the legs from the lower one
  (`motion.representation.part_channels`), as `Generator` composes a model without two stream codes. The mixed
  features are tokenized again, so a following segment continues from the mixed motion.
- Seeds: the codes of a sentence's first segment are sampled with the sentence's seed; every other clause with a
  seed drawn from (seed, segment, clause) (`clause_seed`). The same seed gives the same take, alone or in a batch.
- Positions: features from the tokenizer, positions from the start state, fitted to the length model's `Generator`
  rigid body with planted feet. A start pose from outside (`initial_poses`, the paper path) is refused.
"""

from __future__ import annotations

import os
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from kinetext.generation.clauses import ClausePlan, Segment, split_clauses
from kinetext.generation.generate import DEFAULT_FIT, Generation, Generator, total_frames
from kinetext.generation.request import ORIGIN, GenerationRequest
from kinetext.generation.snap import SnapState, snap_plans
from kinetext.models.masked import load_masked, sentence_encoder
from kinetext.models.rvq import load_tokenizer
from kinetext.motion.fit import FitConfig, fit_motion
from kinetext.motion.representation import from_features, part_channels
from kinetext.text.lexicon import Lexicon, LexiconError
from kinetext.text.words import validate_sentence

DEFAULT_DECODING = {"iterations": 10, "temperature": 1.0, "guidance": 3.0}
DEFAULT_OVERLAP = 2  # tokens of segment k-1 that segment k is inpainted from (8 frames at x4 down-sampling)


def find_tokenizer(masked_path: Path, recorded: dict) -> Path:
    """The tokenizer of a generator file: the file its header names, beside it, else where it was at training (the
    header's `path`); the caller checks its sha256."""
    beside = masked_path.parent / str(recorded.get("file", ""))
    if beside.is_file() and beside.resolve() != masked_path.resolve():
        return beside
    trained_at = Path(str(recorded.get("path", "")))
    if recorded.get("path") and trained_at.is_file():
        return trained_at
    raise FileNotFoundError(
        f"{masked_path}: its tokenizer {recorded.get('file')!r} is neither beside it nor at "
        f"{recorded.get('path') or 'a recorded path'}; put it beside the generator"
    )


def training_vocabulary(metadata: dict) -> tuple[dict[str, int] | None, str]:
    """The words a generator file was trained on, and where they came from: its header's `vocabulary` when it
    records one; else the training split of the store its header names (`training.store.path`), when that store is
    still there with the same index.json (its sha256), counted as the paper trainer counts
    (`data.store.training_vocabulary`); else (None, why)."""
    vocab = metadata.get("vocabulary")
    if isinstance(vocab, dict) and vocab:
        return {str(k): int(v) for k, v in vocab.items()}, "the generator file's header"
    recorded = (metadata.get("training") or {}).get("store") or {}
    path = recorded.get("path")
    if not path:
        return None, "the generator file records neither a vocabulary nor its training store"
    from kinetext.data.store import DatasetStore, store_identity
    from kinetext.data.store import training_vocabulary as store_vocabulary

    try:
        store = DatasetStore.open(path)
    except (OSError, ValueError) as e:
        return None, f"its training store {path} is not readable ({str(e).splitlines()[0][:80]})"
    if recorded.get("index_sha256") and store_identity(store)["index_sha256"] != recorded["index_sha256"]:
        return None, f"its training store {path} has changed since (index.json sha256 differs)"
    return store_vocabulary(store), f"the training split of {path}"


def clause_seed(seed: int, segment: int, clause: int) -> int:
    """The seed of clause `clause` (0: the whole-body clause or a pair's lower clause, 1: a pair's upper clause) of
    segment `segment`: the sentence's own seed for (0, 0), else one drawn from (seed, segment, clause)."""
    if segment == 0 and clause == 0:
        return int(seed)
    return int(np.random.SeedSequence([int(seed), segment, clause]).generate_state(1, np.uint64)[0] >> np.uint64(1))


@dataclass
class _Piece:
    """A decoded segment: its codes (T, Q), its features (4T frames, uncropped), where its own frames start in them
    (`start`: the frames before belong to the known prefix) and how many are its own (`frames`)."""

    codes: np.ndarray
    features: np.ndarray
    start: int
    frames: int

    @property
    def own(self) -> np.ndarray:
        return self.features[self.start : self.start + self.frames]


@dataclass(frozen=True)
class _Job:
    row: int  # sentence
    segment: int
    clause: int  # 0: whole / lower, 1: upper
    text: str
    tokens: int
    seed: int
    known: np.ndarray | None  # (tokens, Q) codes, -1 free


class MaskedGenerator:
    """A loaded masked token generator, its tokenizer and sentence encoder; the lengths and the body from `lengths`."""

    def __init__(self, masked, tokenizer, encoder, lengths: Generator, fit: FitConfig | None, model_id: str,
                 decoding: dict | None = None, lexicon: Lexicon | None = None, overlap: int = DEFAULT_OVERLAP,
                 vocabulary_source: str = "", blend: bool = True, snap: SnapState | None = None):  # fmt: skip
        self.masked, self.tokenizer, self.encoder, self.lengths = masked, tokenizer, encoder, lengths
        self.snapping = snap if snap is not None else SnapState(None, False)
        self.ckpt = masked  # `.metadata` for the batch job's record, as `Generator.ckpt`
        self.fit, self.model_id = fit, model_id
        self.fps = float(tokenizer.fps)
        if abs(self.fps - lengths.fps) > 1e-6:
            raise ValueError(f"the tokenizer is at {self.fps:g} fps, the length model's generator at {lengths.fps:g}")
        self.decoding = {**DEFAULT_DECODING, **(decoding or {})}
        self.factor = int(masked.tokenizer["factor"])
        self.max_tokens = int(masked.config.model.max_tokens)
        self.max_frames = self.max_tokens * self.factor
        if not 0 <= overlap < self.max_tokens:
            raise ValueError(f"overlap must be in 0..{self.max_tokens - 1} tokens, got {overlap}")
        self.overlap = int(overlap)
        self.blend = bool(blend)
        self.lexicon = lexicon
        self.vocabulary_source = vocabulary_source
        parts = part_channels()
        self._arms = np.concatenate([parts["left_arm"], parts["right_arm"]])

    @classmethod
    def load(cls, path: str | os.PathLike, tokenizer: str | os.PathLike | None = None, lengths: Generator | None = None,
             fit: FitConfig | None = None, encoder=None, decoding: dict | None = None, lexicon: bool = True,
             overlap: int = DEFAULT_OVERLAP, blend: bool = True, snap: bool = True) -> MaskedGenerator:  # fmt: skip
        """`tokenizer`: its file (default: `find_tokenizer`; checked by its sha256).
        `lengths`: the paper-model Generator whose length model and body are used (default: the bundled one).
        `fit`: the body fit (default: `lengths`' own). `lexicon`: read unseen words through WordNet where the
        training vocabulary is known (`training_vocabulary`); False reads every sentence as written. `snap`: read
        each clause of a request with `lexicon` as its nearest training sentence when the bank of that vocabulary's
        store is built (`kinetext.generation.snap`; the file's own sentence encoder searches it when it is the
        sided one)."""
        p = Path(path)
        masked = load_masked(p)
        tok_path = Path(tokenizer) if tokenizer is not None else find_tokenizer(p, masked.tokenizer)
        masked.check_tokenizer(tok_path)
        enc = encoder if encoder is not None else sentence_encoder(masked.config.model.text)
        if enc.identity != masked.text_encoder["identity"]:
            raise ValueError(f"{p}: trained with sentence encoder {masked.text_encoder['identity']!r}, not "
                             f"{enc.identity!r}")  # fmt: skip
        gen = lengths if lengths is not None else Generator.load()
        lex, source, vocab = None, "off", None
        if lexicon or snap:
            vocab, source = training_vocabulary(masked.metadata)
            lex = Lexicon(vocab) if vocab and lexicon else None
        snapping = SnapState(vocab, snap, enc if getattr(enc, "side_scale", None) else None)
        return cls(masked, load_tokenizer(tok_path), enc, gen, gen.fit if fit is None else fit,
                   f"{p.name} (masked, tokenizer {tok_path.name})", decoding, lex, overlap,
                   source if lexicon else "off", blend, snapping)  # fmt: skip

    # ---- lengths ---------------------------------------------------------------------------------------------
    def planned_frames(self, sentence: str) -> int:
        """The default length (frames) `generate` would choose for `sentence` (its clause plan, the length model)."""
        text = self._read(validate_sentence(sentence), True)[0]
        return int(sum(self._lengths(split_clauses(text), None)))

    def _lengths(self, plan: ClausePlan, total: int | None) -> list[int]:
        """Frames per segment, shared as the paper Generator shares them, each within what one decode can make."""
        shares = self.lengths.segment_lengths(plan, total)  # Generator's sharing: one definition
        cap = [self.max_frames] + [self.max_frames - self.overlap * self.factor] * (len(shares) - 1)
        return [int(max(1, min(n, c))) for n, c in zip(shares, cap, strict=True)]

    def _read(self, text: str, lexicon: bool) -> tuple[str, list[tuple[str, str]]]:
        if not (lexicon and self.lexicon is not None):
            return text, []
        try:
            return self.lexicon.rewrite(text)
        except LexiconError as e:  # no usable WordNet: read as written, say so once
            warnings.warn(f"{e}; unseen words are read as written", stacklevel=3)
            self.lexicon = None
            return text, []

    # ---- decoding --------------------------------------------------------------------------------------------
    def _prefix(self, prev: _Piece | None) -> tuple[int, np.ndarray | None]:
        """(frames of the known prefix before the segment's own first frame, the prefix codes) after `prev`."""
        if prev is None or self.overlap == 0:
            return 0, None
        o = min(self.overlap, len(prev.codes))
        first = len(prev.codes) - o  # prev's first overlapping token
        return prev.start + prev.frames - first * self.factor, prev.codes[first:]

    def _decode(self, requests: list[_Job], vectors: dict[str, np.ndarray], batch_size: int) -> list[np.ndarray]:
        codes: list[np.ndarray] = [np.zeros(0)] * len(requests)
        q = int(self.masked.config.model.num_quantizers)
        for a in range(0, len(requests), batch_size):
            chunk = requests[a : a + batch_size]
            text = torch.from_numpy(np.stack([vectors[r.text] for r in chunk]).astype(np.float32))
            known = [None if r.known is None else torch.from_numpy(r.known) for r in chunk]
            if all(k is None for k in known):
                known = None
            out = self.masked.model.sample(text, [r.tokens for r in chunk], [r.seed for r in chunk], known=known,
                                           **self.decoding)  # fmt: skip
            for i, c in enumerate(out):
                codes[a + i] = c.numpy()[:, :q]
        return codes

    def generate_batch(
        self,
        sentences: Sequence[str],
        seconds: float | None = None,
        frames: int | None = None,
        seed: int = 0,
        split: bool = True,
        batch_size: int = 32,
        progress: bool = False,
        initial_poses: np.ndarray | None = None,
        starts: Sequence[tuple[tuple[float, float], float]] | None = None,
        lexicon: bool = True,
        seeds: Sequence[int] | None = None,
    ) -> list[Generation]:
        """One take per sentence (`seeds`: one seed per sentence; default `seed` for all): a list of requests for
        `run`. `initial_poses` is refused."""
        if isinstance(sentences, str):
            raise ValueError("generate_batch takes a list of sentences")
        if initial_poses is not None:
            raise ValueError("the masked generator starts from its own pose: it takes no initial pose")
        seeds = [int(seed)] * len(sentences) if seeds is None else [int(s) for s in seeds]
        if len(seeds) != len(sentences):
            raise ValueError(f"{len(seeds)} seeds for {len(sentences)} sentences")
        if starts is not None and len(starts) != len(sentences):
            raise ValueError(f"starts must have one ((x, z), heading) per sentence, got {len(starts)}")
        total = total_frames(seconds, frames, self.fps)
        requests = [
            GenerationRequest(
                s,
                frames=total,
                start=ORIGIN if starts is None else starts[i],
                seed=seeds[i],
                split=split,
                lexicon=lexicon,
            )  # fmt: skip
            for i, s in enumerate(sentences)
        ]
        return self.run(requests, batch_size=batch_size, progress=progress)

    def run(
        self,
        requests: Sequence[GenerationRequest],
        batch_size: int = 32,
        progress: bool = False,
        on_batch: Callable[[int], None] | None = None,
    ) -> list[Generation]:
        """`Generator.run` for this family: one take per request; the k-th segments of all requests are decoded
        together, `batch_size` clauses at a time (a take depends on its seed only). An `initial_pose` is refused.
        `on_batch(n)` is told when n requests are done."""
        if isinstance(requests, (str, GenerationRequest)):
            raise ValueError("run takes a list of GenerationRequests")
        if batch_size < 1:
            raise ValueError(f"batch_size must be at least 1, got {batch_size}")
        if any(r.initial_pose is not None for r in requests):
            raise ValueError("the masked generator starts from its own pose: it takes no initial pose")
        if not requests:
            return []
        originals = [validate_sentence(r.sentence) for r in requests]
        seeds = [int(r.seed) for r in requests]
        read = [self._read(s, r.lexicon) for s, r in zip(originals, requests, strict=True)]
        plans = [
            split_clauses(t) if r.split else ClausePlan(t, (Segment(t, t),))
            for (t, _), r in zip(read, requests, strict=True)
        ]
        plans, snapped = snap_plans(self.snapping, plans, [r.lexicon for r in requests])
        read = [(t, changes + more) for (t, changes), more in zip(read, snapped, strict=True)]
        lengths = [self._lengths(p, r.frames) for p, r in zip(plans, requests, strict=True)]
        texts = sorted({c for p in plans for s in p.segments for c in (s.upper, s.lower)})
        vectors = dict(zip(texts, np.asarray(self.encoder.encode(texts), np.float32), strict=True))
        pieces: dict[tuple[int, int], _Piece] = {}
        for k in range(max(len(p.segments) for p in plans)):
            jobs = []
            for i, p in enumerate(plans):
                if k >= len(p.segments):
                    continue
                start, prefix = self._prefix(pieces.get((i, k - 1)))
                tokens = -(-(start + lengths[i][k]) // self.factor)
                known = None
                if prefix is not None:
                    known = np.full((tokens, prefix.shape[1]), -1, np.int64)
                    known[: len(prefix)] = prefix
                seg = p.segments[k]
                clauses = [seg.lower] if not seg.superimposed else [seg.lower, seg.upper]
                for c, text in enumerate(clauses):
                    jobs.append(_Job(i, k, c, text, tokens, clause_seed(seeds[i], k, c), known))
            codes = self._decode(jobs, vectors, batch_size)
            by_row: dict[int, list[tuple[_Job, np.ndarray]]] = {}
            for r, c in zip(jobs, codes, strict=True):
                by_row.setdefault(r.row, []).append((r, c))
            for i, done in by_row.items():
                start = self._prefix(pieces.get((i, k - 1)))[0]
                feats = [self.tokenizer.detokenize(c) for _, c in done]
                if len(done) == 1:
                    piece = _Piece(done[0][1], feats[0], start, lengths[i][k])
                else:  # a superimposed pair: arms from the upper clause, the rest from the lower
                    mixed = feats[0].copy()
                    mixed[:, self._arms] = feats[1][:, self._arms]
                    again = self.tokenizer.tokenize(mixed)
                    piece = _Piece(again if len(again) == len(done[0][1]) else done[0][1], mixed, start,
                                   lengths[i][k])  # fmt: skip
                pieces[(i, k)] = piece
        out: list[Generation] = []
        bones = self.lengths.bone_lengths() if self.fit is not None else None
        for i, p in enumerate(plans):
            own = [pieces[(i, k)].own.copy() for k in range(len(p.segments))]
            for k in range(1, len(own) if self.blend else 0):  # cross-fade over the frames both segments decode
                piece = pieces[(i, k)]
                m = min(piece.start, len(own[k - 1]))
                if m == 0:
                    continue
                w = (np.arange(1, m + 1, dtype=np.float32) / (m + 1))[:, None]
                own[k - 1][-m:] = (1 - w) * own[k - 1][-m:] + w * piece.features[piece.start - m : piece.start]
            raw = np.concatenate(own).astype(np.float32)
            pos = from_features(raw, *requests[i].start)
            if bones is not None:
                pos = fit_motion(pos, bones, self.fps, self.fit)
            bounds = np.cumsum([0] + [len(x) for x in own])
            segs = [{"start": int(bounds[k]), "end": int(bounds[k + 1]), "upper": s.upper, "lower": s.lower}
                    for k, s in enumerate(p.segments)]  # fmt: skip
            out.append(Generation(originals[i], np.asarray(pos, np.float32), self.fps, raw, segs, self.model_id,
                                  seeds[i], read[i][1]))  # fmt: skip
        if on_batch is not None:
            on_batch(len(requests))
        return out

    def fit_body(self, positions: np.ndarray, config: FitConfig = DEFAULT_FIT) -> np.ndarray:
        """(T, 21, 3) positions fitted as `run` fits them: to the length Generator's rigid body, feet planted."""
        return fit_motion(positions, self.lengths.bone_lengths(), self.fps, config)

    def generate(self, sentence: str, seconds: float | None = None, frames: int | None = None, seed: int = 0,
                 split: bool = True, lexicon: bool = True) -> Generation:  # fmt: skip
        return self.generate_batch([sentence], seconds=seconds, frames=frames, seed=seed, split=split,
                                   lexicon=lexicon)[0]  # fmt: skip

    def generate_takes(self, sentence: str, takes: int, seed: int = 0, seconds: float | None = None,
                       frames: int | None = None, split: bool = True,
                       lexicon: bool = True) -> list[Generation]:  # fmt: skip
        """`takes` takes of one sentence, seeds `seed` .. `seed + takes - 1`, decoded as one batch."""
        if not 1 <= takes <= 64:
            raise ValueError(f"takes must be in 1..64, got {takes}")
        return self.generate_batch([sentence] * takes, seconds=seconds, frames=frames, split=split, lexicon=lexicon,
                                   seeds=[seed + k for k in range(takes)])  # fmt: skip
