"""Sentences -> global joint positions (mm, y-up) with a trained checkpoint: lengths, clauses, batching.

- Length: `--frames`/`--seconds` when given, else the checkpoint's length model (`generation.length`) on the
  mean-pooled word features; `DEFAULT_SECONDS` if the checkpoint has none.
- Multi-action prompts (`generation.clauses`): each sequential segment is decoded from the previous segment's
  last (normalised) pose; the segments' features are concatenated before the trajectory is integrated once, so
  positions and heading continue across the joins. A superimposed pair ("A while B") is composed on the two
  streams: the upper-body code Z_ub from the upper clause and the lower-body code Z_lb from the lower clause,
  decoded together (paper 3.1: the decoder takes one code per stream). A model without two stream codes falls
  back to mixing features: arm channels from the upper clause, trunk (with the trajectory) and legs from the
  lower one. With a total length given, it is shared between segments in proportion to their predicted lengths.
- Requests (`Generator.run`, the one road to positions; `generate_batch` is its shorthand): every request's k-th
  segment is generated in one step (one seed per batch, sorted by length, `batch_size` at a time), decoded at the
  batch's longest length and cut: exact for a causal decoder (`Generator.causal` tries it once); a model that is
  not is batched at equal lengths only.
- Seeds: the models here are deterministic, so `seed` has no effect on them (it is recorded in the metadata;
  `torch.manual_seed(seed)` is still called before every batch, for a future stochastic generator).
- The body (`Generator.fit`, on by default): the positions are fitted to one rigid body, the checkpoint's fixed
  bone lengths (the bundle's `body`, `kinetext.models.bundle`), with planted feet (`kinetext.motion.fit`), so
  every file written from a Generation shows the same motion. `fit=None` keeps the positions as the model predicts
  them (research); `Generation.features` are always the model's own (unfitted) features.
"""

from __future__ import annotations

import os
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from kinetext.generation.clauses import ClausePlan, Segment, split_clauses
from kinetext.generation.request import ORIGIN, GenerationRequest, Start
from kinetext.generation.snap import SnapState, snap_plans
from kinetext.models.bundle import ModelBundle, TextEncoderSpec
from kinetext.models.length import LengthModel, pool_words
from kinetext.motion.fit import FitConfig, fit_motion
from kinetext.motion.representation import FEATURE_DIM, from_features, part_channels
from kinetext.text.lexicon import Lexicon, LexiconError
from kinetext.text.words import validate_sentence

ASSETS = Path(__file__).resolve().parents[1] / "assets"
BUNDLED_CHECKPOINT = ASSETS / "kinetext-bandai-cmu-cpu.safetensors"
DEFAULT_SECONDS = 4.0
MAX_SECONDS = 120.0
DEFAULT_FIT = FitConfig()  # rigid body, planted feet (kinetext.motion.fit)
CAUSAL_PROBE_FRAMES = 24  # `Generator.causal` decodes this many frames and half of them
WORD_CACHE_SENTENCES = 2048  # word features kept per Generator (~60 kB each with MiniLM)

WordFn = Callable[[list[str]], list[np.ndarray]]


@dataclass
class Generation:
    """One generated motion and how it was made."""

    sentence: str
    positions: np.ndarray  # (T, 21, 3) float32, mm, y-up
    fps: float
    features: np.ndarray  # (T, 64) float32, de-normalised
    segments: list[dict] = field(default_factory=list)  # {"start", "end", "upper", "lower"} in frames
    model_id: str = ""
    seed: int = 0
    rewrites: list[tuple[str, str]] = field(default_factory=list)  # (word, read as) by `text.lexicon`

    @property
    def frames(self) -> int:
        return int(self.positions.shape[0])

    def file_metadata(self) -> dict:
        """What its files record beyond the sentence and the model: `output_metadata`."""
        return output_metadata(self)

    def rewrites_text(self) -> str:
        """The rewrites as a user reads them: "'veers' as 'turns', ..." ("" when none)."""
        return ", ".join(f"{a!r} as {b!r}" for a, b in self.rewrites)


def total_frames(seconds: float | None, frames: int | None, fps: float) -> int | None:
    """The total length a user asked for, in frames at `fps` (`seconds` rounded half up), checked against
    MAX_SECONDS; None when neither is given (the length model decides)."""
    if seconds is not None and frames is not None:
        raise ValueError("give seconds or frames, not both")
    if seconds is not None:
        if not (np.isfinite(seconds) and 0 < seconds <= MAX_SECONDS):
            raise ValueError(f"seconds must be in (0, {MAX_SECONDS}], got {seconds}")
        return max(1, int(np.floor(seconds * fps + 0.5)))
    if frames is not None:
        if not 1 <= int(frames) <= MAX_SECONDS * fps:
            raise ValueError(f"frames must be in 1..{int(MAX_SECONDS * fps)}, got {frames}")
        return int(frames)
    return None


def output_metadata(result: Generation | object) -> dict:
    """What a generated motion's files record beyond the sentence and the model (`ExportOptions.extra`): seed,
    segments, rewrites (of a `Generation`, or `kinetext.api`'s motion), so the command's files and the API's agree."""
    extra: dict = {"seed": result.seed, "segments": result.segments}
    if result.rewrites:
        extra["rewrites"] = [list(r) for r in result.rewrites]
    return extra


@dataclass(frozen=True)
class _Job:
    key: tuple[int, int]  # (sentence, segment)
    upper: str
    lower: str
    frames: int


def resolve_checkpoint(path: str | os.PathLike | None) -> Path:
    """The checkpoint to use: `path`, or the bundled one; a clear FileNotFoundError when it is missing."""
    if path is None:
        if not BUNDLED_CHECKPOINT.exists():
            raise FileNotFoundError(
                f"{BUNDLED_CHECKPOINT}: the bundled checkpoint is not installed; "
                "train one with `kinetext train` and pass --checkpoint PATH"
            )
        return BUNDLED_CHECKPOINT
    p = Path(path)
    if not p.exists():
        raise FileNotFoundError(f"{p}: no such checkpoint")
    return p


def _seed(seed: int, device: torch.device) -> None:
    """`torch.manual_seed(seed)`; on CPU only the CPU generator (the CUDA half records a Python
    stack trace on every call; `benchmarks/bench_generate.py` times the call)."""
    if device.type == "cpu":
        torch.default_generator.manual_seed(seed)
    else:
        torch.manual_seed(seed)


_ENCODERS: dict[str, object] = {}  # spec -> encoder: every Generator of a process shares one loaded text model


def _encoder_fn(text_encoder: TextEncoderSpec, trusted: bool = False) -> WordFn:
    from kinetext.text.encoders import checkpoint_encoder_spec, make_encoder

    spec = checkpoint_encoder_spec(text_encoder.spec, trusted)  # bert:DIR only with --trust-checkpoint
    enc = _ENCODERS.get(spec)
    if enc is None:
        enc = _ENCODERS.setdefault(spec, make_encoder(spec))
    want = text_encoder.identity
    if want and enc.identity != want and not trusted:
        raise ValueError(
            f"checkpoint was trained with text encoder {want!r}, but {spec!r} here is {enc.identity!r}: its word "
            "features differ; pass --trust-checkpoint to use it anyway"
        )
    if want and enc.identity != want:  # trusted: usable, but say so
        warnings.warn(
            f"checkpoint was trained with text encoder {want!r}, but {spec!r} here is {enc.identity!r}; "
            "its word features may differ",
            stacklevel=3,
        )
    return enc.encode


class Generator:
    """A model bundle (`kinetext.models.bundle`) and its text encoder; `generate` / `generate_batch` turn sentences
    into motions."""

    def __init__(
        self,
        bundle: ModelBundle,
        words: WordFn | None = None,
        device: str | torch.device = "cpu",
        model_id: str | None = None,
        fit: FitConfig | None = DEFAULT_FIT,
        lexicon: bool = True,
        snap: bool = True,
    ):
        """`lexicon`: read words the model never saw through WordNet (`kinetext.text.lexicon`), where the
        bundle holds its training vocabulary; False reads every sentence as written. `snap`: read each clause of a
        request with `lexicon` as its nearest training sentence (`kinetext.generation.snap`) when the bank of
        the model's training store is built; False never."""
        self.ckpt = bundle  # the model bundle (`.metadata`: the header, for the batch job's record)
        vocab = bundle.vocabulary
        self.lexicon = Lexicon(vocab.counts) if lexicon and vocab is not None and vocab.counts else None
        self.snapping = SnapState(vocab.counts if snap and vocab is not None else None, snap)
        self.fit = fit  # None: the model's positions as predicted (research); else fitted (kinetext.motion.fit)
        self._bones: np.ndarray | None = None
        self.model = bundle.model.to(device).eval()
        self.device = torch.device(device)
        self._words_fn = words if words is not None else _encoder_fn(bundle.text_encoder, bundle.trusted)
        self._word_cache: dict[str, np.ndarray] = {}
        self.fps = float(bundle.fps)
        self.mean = np.asarray(bundle.normalisation.mean, dtype=np.float32)
        self.std = np.asarray(bundle.normalisation.std, dtype=np.float32)
        self.length_model: LengthModel | None = bundle.length.model
        self._length_error = bundle.length.error  # a broken length model only matters when no length is given
        self.model_id = model_id or f"{bundle.kind}"
        self._parts = part_channels()

    @classmethod
    def load(
        cls,
        path: str | os.PathLike | None = None,
        device: str = "cpu",
        words: WordFn | None = None,
        threads: int | None = None,
        fit: FitConfig | None = DEFAULT_FIT,
        trust: bool = False,
        lexicon: bool = True,
        snap: bool = True,
    ):
        """`fit`: the body fit (`kinetext.motion.fit`; None: the positions as the model predicts them).
        `threads`: when given, `torch.set_num_threads(threads)` for the process (1 is fastest for generation:
        its matrix products are tiny, and a second thread only waits, the more so on a busy machine;
        `benchmarks/bench_generate.py --threads N`, docs/benchmarks.md "Generation")."""
        from kinetext.models.bundle import load_bundle

        if threads is not None:
            if threads < 1:
                raise ValueError(f"threads must be at least 1, got {threads}")
            torch.set_num_threads(threads)

        p = resolve_checkpoint(path)
        from kinetext.generation.families import family_of

        if (family := family_of(p)) is not None:  # another family's file (kinetext.generation.families)
            return family.load(p, fit=fit, lexicon=lexicon, snap=snap)
        bundle = load_bundle(p, device=device, trust=trust)
        model_id = f"{p.name} ({bundle.kind}, kinetext {bundle.kinetext_version})"
        return cls(bundle, words=words, device=device, model_id=model_id, fit=fit, lexicon=lexicon, snap=snap)

    def bone_lengths(self) -> np.ndarray:
        """The body's fixed bone lengths (20,) mm that generation fits to (the bundle's `body`)."""
        if self._bones is None:
            self._bones = self.ckpt.body.lengths()
        return self._bones

    def _fit_bones(self) -> np.ndarray | None:
        """The body to fit to, or None (with one warning) for a checkpoint that has no usable one, e.g. one
        without a `body` header whose default pose is degenerate: its motions are then written unfitted."""
        try:
            return self.bone_lengths()
        except ValueError as e:
            warnings.warn(f"{e}; positions are written as the model predicts them (no body fit)", stacklevel=3)
            self.fit = None
            return None

    # ---- words and lengths ---------------------------------------------------------------------------------
    def word_features(self, sentences: Sequence[str]) -> list[np.ndarray]:
        if len(self._word_cache) > WORD_CACHE_SENTENCES:  # bounded: a long batch or the demo sees many sentences
            self._word_cache.clear()
        missing = list(dict.fromkeys(s for s in sentences if s not in self._word_cache))
        if missing:
            for s, w in zip(missing, self._words_fn(missing), strict=True):
                w = np.asarray(w, dtype=np.float32)
                if w.ndim != 2 or w.shape[0] == 0:
                    raise ValueError(f"text encoder returned {w.shape} word features for {s!r}")
                self._word_cache[s] = w
        return [self._word_cache[s] for s in sentences]

    def predict_frames(self, sentences: Sequence[str]) -> np.ndarray:
        """Default lengths (frames at self.fps) for whole sentences."""
        if not sentences:
            return np.zeros(0, dtype=np.int64)
        if self._length_error:
            raise ValueError(f"checkpoint: its length model is unusable ({self._length_error}); give seconds or frames")
        if self.length_model is None:
            return np.full(len(sentences), max(1, int(np.floor(DEFAULT_SECONDS * self.fps + 0.5))), dtype=np.int64)
        return self.length_model.predict(pool_words(self.word_features(sentences)))

    def planned_frames(self, sentence: str) -> int:
        """The default length (frames) `generate` would choose for `sentence`: its clause plan and length model."""
        from kinetext.generation.clauses import split_clauses

        return int(sum(self.segment_lengths(split_clauses(sentence), None)))

    def segment_lengths(self, plan: ClausePlan, total: int | None) -> list[int]:
        k = len(plan.segments)
        if total is not None and (k == 1 or self._length_error):
            pred = np.ones(k)  # nothing to share, or no usable predictor: equal shares
        else:
            texts = [t for s in plan.segments for t in (s.upper, s.lower)]
            pred = self.predict_frames(texts).reshape(-1, 2).max(axis=1)  # a pair lasts as long as its longer clause
        if total is None and pred.sum() > MAX_SECONDS * self.fps:  # many clauses: the default stays within the cap
            total = int(MAX_SECONDS * self.fps)
        if total is None:
            return [int(n) for n in pred]
        if total < k:
            raise ValueError(f"{total} frames cannot hold {k} clauses; give more or use --no-split")
        share = total * pred / pred.sum()
        out = np.maximum(1, np.floor(share)).astype(int)
        while out.sum() < total:  # largest remainders first
            out[int(np.argmax(share - out))] += 1
        while out.sum() > total:
            out[int(np.argmax(np.where(out > 1, out - share, -np.inf)))] -= 1
        return [int(n) for n in out]

    # ---- the model -----------------------------------------------------------------------------------------
    def _pad(self, sentences: list[str]) -> tuple[torch.Tensor, torch.Tensor]:
        w = self.word_features(sentences)
        k = w[0].shape[1]
        out = np.zeros((len(w), max(len(x) for x in w), k), dtype=np.float32)
        for i, x in enumerate(w):
            out[i, : len(x)] = x
        return torch.from_numpy(out).to(self.device), torch.tensor([len(x) for x in w], device=self.device)

    def _two_stream(self) -> bool:
        return len(self.model.code_dims) == 2  # upper- and lower-body codes (MotionTextModel.code_dims)

    def _start(self, initial: torch.Tensor, fresh: torch.Tensor, codes) -> torch.Tensor:
        """The first segment of a sentence starts from the pose its sentence codes predict when the model has a
        start-pose head (kinetext's recipe); later segments, and other models, keep `initial`."""
        if not self.model.has_start_head or not bool(fresh.any()):
            return initial
        return torch.where(fresh[:, None], self.model.start_pose(codes).to(initial.dtype), initial)

    @torch.no_grad()
    def _run(self, jobs: list[_Job], initial: torch.Tensor, fresh: torch.Tensor, n: int | None = None) -> torch.Tensor:
        """One batch: (B, 64) normalised initial poses -> (B, n, 64) normalised features, n the batch's longest
        length unless given (the causality probe asks for more). `fresh` (B,) marks the rows that start a sentence
        from the model's own start (not from a previous segment or a given pose)."""
        n = max(j.frames for j in jobs) if n is None else n
        frames = torch.tensor([j.frames for j in jobs], device=self.device)  # each row's own length (a clock reads it)
        whole = all(j.upper == j.lower for j in jobs)
        if whole:
            words, lengths = self._pad([j.upper for j in jobs])
            if self.model.has_start_head:
                codes = self.model.encode_text(words, lengths)
                return self.model.decode(codes, self._start(initial, fresh, codes), n, frames)
            return self.model.generate(words, lengths, n, initial, frames)
        if self._two_stream():
            wu, lu = self._pad([j.upper for j in jobs])
            wl, ll = self._pad([j.lower for j in jobs])
            upper = self.model.encode_text(wu, lu)
            lower = self.model.encode_text(wl, ll)
            codes = (upper[0], lower[1])
            return self.model.decode(codes, self._start(initial, fresh, codes), n, frames)
        wu, lu = self._pad([j.upper for j in jobs])
        wl, ll = self._pad([j.lower for j in jobs])
        out = self.model.generate(wl, ll, n, initial, frames).clone()
        up = self.model.generate(wu, lu, n, initial, frames)
        arms = np.concatenate([self._parts["left_arm"], self._parts["right_arm"]])
        idx = torch.as_tensor(arms, device=out.device)
        out[:, :, idx] = up[:, :, idx]
        return out

    _causal: bool | None = None  # tried once per Generator (`causal`)

    def causal(self, sentence: str, seed: int = 0, frames: int = CAUSAL_PROBE_FRAMES) -> bool:
        """Whether a row's frames do not depend on how many frames its batch decodes, given the row's own length,
        so that a batch of different lengths can be decoded at its longest and cut: tried on `sentence` (from the
        default pose) once per Generator, not assumed. A model for which it fails is batched at equal lengths."""
        if self._causal is None:
            job = _Job((0, 0), sentence, sentence, frames // 2)
            pose = self.model.default_initial_pose.detach().to(self.device, torch.float32)[None]
            fresh = torch.zeros(1, dtype=torch.bool, device=self.device)
            _seed(seed, self.device)
            long = self._run([job], pose, fresh, n=frames)[:, : frames // 2]
            _seed(seed, self.device)
            short = self._run([job], pose, fresh)
            self._causal = bool(torch.allclose(long, short, atol=1e-5, rtol=1e-4))
        return self._causal

    def _batches(self, jobs: list[_Job], seeds: list[int], batch_size: int) -> list[tuple[int, list[_Job]]]:
        """One step's jobs -> (seed, batch) in decoding order: the jobs of one seed together, sorted by length,
        `batch_size` at a time; for a model that is not `causal`, only jobs of equal length share a batch."""
        out: list[tuple[int, list[_Job]]] = []
        for seed in sorted({seeds[j.key[0]] for j in jobs}):
            mine = sorted((j for j in jobs if seeds[j.key[0]] == seed), key=lambda j: j.frames)
            if len({j.frames for j in mine}) > 1 and not self.causal(mine[0].upper, seed):
                groups: dict[int, list[_Job]] = {}
                for j in mine:
                    groups.setdefault(j.frames, []).append(j)
                runs = list(groups.values())
            else:
                runs = [mine]
            out += [(seed, run[b : b + batch_size]) for run in runs for b in range(0, len(run), batch_size)]
        return out

    # ---- public --------------------------------------------------------------------------------------------
    def generate(
        self,
        sentence: str,
        seconds: float | None = None,
        frames: int | None = None,
        seed: int = 0,
        split: bool = True,
        lexicon: bool = True,
    ) -> Generation:
        return self.generate_batch([sentence], seconds=seconds, frames=frames, seed=seed, split=split, lexicon=lexicon)[
            0
        ]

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
        starts: Sequence[Start] | None = None,
        lexicon: bool = True,
    ) -> list[Generation]:
        """Generate every sentence with one length, seed and options: `run` on one `GenerationRequest` each.

        `lexicon` (with a Generator built with one): words outside the training vocabulary are read as their WordNet
        relatives (`kinetext.text.lexicon`; `Generation.rewrites` lists them); False: as written.

        `initial_poses` (N, 64) raw (de-normalised) features start each sentence instead of the model's own start
        (the pose predicted from the sentence by a model with a start-pose head, else its default pose);
        `starts` gives each one's ((x, z) mm, heading rad) on the floor (default: origin, facing +z)."""
        if isinstance(sentences, str):
            raise ValueError("generate_batch takes a list of sentences")
        if not sentences:
            return []
        if batch_size < 1:
            raise ValueError(f"batch_size must be at least 1, got {batch_size}")
        total = total_frames(seconds, frames, self.fps)
        init = None
        if initial_poses is not None:
            init = np.asarray(initial_poses, dtype=np.float32)
            if init.shape != (len(sentences), FEATURE_DIM):
                raise ValueError(f"initial_poses must be ({len(sentences)}, {FEATURE_DIM}), got {init.shape}")
        if starts is not None and len(starts) != len(sentences):
            raise ValueError(f"starts must have one ((x, z), heading) per sentence, got {len(starts)}")
        requests = [
            GenerationRequest(
                s,
                frames=total,
                initial_pose=None if init is None else init[i],
                start=ORIGIN if starts is None else starts[i],
                seed=seed,
                split=split,
                lexicon=lexicon,
            )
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
        """Generate every request (`GenerationRequest`), in order: the one road from this checkpoint to positions.

        Each request's sentence is split into clauses (`split`), its length shared between them (`frames`, else
        the length model's); the k-th segments of all requests are decoded in batches (`_batches`: one seed per
        batch, `batch_size` at a time, sorted by length and cut from the batch's longest when the model is
        `causal`), each from the previous segment's last pose, the request's `initial_pose` or the model's own
        start. The features are de-normalised and integrated from `start`; positions fitted per `self.fit`.
        `on_batch(rows)` is called after every batch (an outer progress bar)."""
        if isinstance(requests, (str, GenerationRequest)):
            raise ValueError("run takes a list of GenerationRequests")
        if batch_size < 1:
            raise ValueError(f"batch_size must be at least 1, got {batch_size}")
        if not requests:
            return []
        plans, originals, rewrites, totals, lengths = [], [], [], [], []
        for r in requests:
            if not isinstance(r, GenerationRequest):
                raise ValueError(f"run takes GenerationRequests, got {type(r).__name__}")
            totals.append(total_frames(None, r.frames, self.fps))
            whole = validate_sentence(r.sentence)
            originals.append(whole)
            changes: list[tuple[str, str]] = []
            if r.lexicon and self.lexicon is not None:
                try:
                    whole, changes = self.lexicon.rewrite(whole)
                except LexiconError as e:  # no usable WordNet: read as written, say so once
                    warnings.warn(f"{e}; unseen words are read as written", stacklevel=2)
                    self.lexicon = None
            rewrites.append(changes)
            plans.append(split_clauses(whole) if r.split else ClausePlan(whole, (Segment(whole, whole),)))
        plans, snapped = snap_plans(self.snapping, plans, [r.lexicon for r in requests])
        for i, plan in enumerate(plans):
            rewrites[i] = rewrites[i] + snapped[i]
            lengths.append(self.segment_lengths(plan, totals[i]))
        seeds = [int(r.seed) for r in requests]
        steps: list[list[tuple[int, list[_Job]]]] = []
        for k in range(max(len(p.segments) for p in plans)):
            jobs = [
                _Job((i, k), p.segments[k].upper, p.segments[k].lower, lengths[i][k])
                for i, p in enumerate(plans)
                if k < len(p.segments)
            ]
            steps.append(self._batches(jobs, seeds, batch_size))
        default = self.model.default_initial_pose.detach().to(self.device, torch.float32)
        given = [i for i, r in enumerate(requests) if r.initial_pose is not None]
        last: dict[int, torch.Tensor] = {}
        if given:
            init = np.stack([requests[i].initial_pose for i in given])
            normed = torch.from_numpy((init - self.mean) / self.std).to(self.device)
            last = {i: normed[k] for k, i in enumerate(given)}
        pieces: dict[tuple[int, int], np.ndarray] = {}
        bar = _progress(sum(len(s) for s in steps), progress)
        try:
            for step in steps:
                for seed, batch in step:
                    init = torch.stack([last.get(j.key[0], default) for j in batch])
                    fresh = torch.tensor([j.key[0] not in last for j in batch], device=self.device)
                    _seed(seed, self.device)
                    out = self._run(batch, init, fresh)
                    for row, j in enumerate(batch):
                        seg = out[row, : j.frames]
                        last[j.key[0]] = seg[-1]
                        pieces[j.key] = seg.float().cpu().numpy()
                    bar.update(1)
                    if on_batch is not None:
                        on_batch(len(batch))
        finally:
            bar.close()
        results = []
        for i, (r, p) in enumerate(zip(requests, plans, strict=True)):
            segs = [pieces[(i, k)] for k in range(len(p.segments))]
            norm = np.concatenate(segs, axis=0)
            feats = (norm * self.std + self.mean).astype(np.float32)
            if feats.shape[1] != FEATURE_DIM:
                raise ValueError(f"model returned {feats.shape[1]} channels, expected {FEATURE_DIM}")
            positions = self._positions(feats, r.start)
            bounds = np.cumsum([0] + [len(s) for s in segs])
            meta = [
                {"start": int(bounds[k]), "end": int(bounds[k + 1]), "upper": s.upper, "lower": s.lower}
                for k, s in enumerate(p.segments)
            ]
            results.append(
                Generation(originals[i], positions, self.fps, feats, meta, self.model_id, seeds[i], rewrites[i])
            )
        return results

    def _positions(self, features: np.ndarray, start: Start) -> np.ndarray:
        positions = from_features(features, *start)
        bones = self._fit_bones() if self.fit is not None else None
        if bones is not None:  # one rigid body with planted feet: every output format shows this motion
            positions = fit_motion(positions, bones, self.fps, self.fit)
        return positions

    def fit_body(self, positions: np.ndarray, config: FitConfig = DEFAULT_FIT) -> np.ndarray:
        """(T, 21, 3) positions fitted as generation fits them (`fit`): to this checkpoint's rigid body
        (`bone_lengths`), feet planted; for positions generated with `fit=None` (evaluation reports both)."""
        return fit_motion(positions, self.bone_lengths(), self.fps, config)


class _NoBar:
    def update(self, n: int = 1) -> None:
        pass

    def close(self) -> None:
        pass


def _progress(total: int, enabled: bool):
    if not enabled:
        return _NoBar()
    from tqdm import tqdm

    return tqdm(total=total, unit="batch", desc="generate")


def generate(
    sentence: str,
    checkpoint: str | os.PathLike | None = None,
    seconds: float | None = None,
    frames: int | None = None,
    seed: int = 0,
    split: bool = True,
    device: str = "cpu",
) -> Generation:
    """One sentence -> a Generation, loading the checkpoint (the bundled one by default)."""
    return Generator.load(checkpoint, device=device).generate(sentence, seconds, frames, seed, split)
