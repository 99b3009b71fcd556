"""kinetext's generative family on the road to positions: a masked token generator (kinetext.models.masked) and its
motion tokenizer (kinetext.models.rvq) turned into `Generation`s, as `Generator` turns the paper's model.

`MaskedGenerator.generate_batch` takes the arguments `Generator.generate_batch` takes, so the benchmarks
(`kinetext.evaluation.fidelity`, experiments/fresh_fidelity.py) score it unchanged. A take: the sentence's length
(given, or the length model of a paper-model `Generator`, by default the bundled one), its sentence vector, codes
sampled with the request's seed (several seeds: several takes; the same seed: the same take, alone or in a batch),
features from the tokenizer, positions from the start state, fitted to that Generator's rigid body with planted
feet. Not yet: the clause splitter's "then" segments decoded in turn (a sentence is decoded whole, one segment), the
lexicon (the sentence vector reads any word), and a start pose given from outside (the paper path): refused.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
import torch

from kinetext.generation.generate import DEFAULT_FIT, MAX_SECONDS, Generation, Generator
from kinetext.generation.request import ORIGIN, GenerationRequest
from kinetext.models.masked import MiniLMSentenceEncoder, load_masked, tokens_for_frames
from kinetext.models.rvq import load_tokenizer
from kinetext.motion.fit import FitConfig, fit_motion
from kinetext.motion.representation import from_features
from kinetext.text.words import validate_sentence

DEFAULT_DECODING = {"iterations": 10, "temperature": 1.0, "guidance": 3.0}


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


class MaskedGenerator:
    """A loaded masked token generator, its tokenizer and sentence encoder; the lengths and the body from `lengths`."""

    def __init__(self, masked, tokenizer, encoder, lengths: Generator, fit: FitConfig | None, model_id: str,
                 decoding: dict | None = None):  # fmt: skip
        self.masked, self.tokenizer, self.encoder, self.lengths = masked, tokenizer, encoder, lengths
        self.ckpt = masked  # `.metadata` for the batch job's record, as `Generator.ckpt`
        self.fit, self.model_id = fit, model_id
        self.fps = float(tokenizer.fps)
        if abs(self.fps - lengths.fps) > 1e-6:
            raise ValueError(f"the tokenizer is at {self.fps:g} fps, the length model's generator at {lengths.fps:g}")
        self.decoding = {**DEFAULT_DECODING, **(decoding or {})}
        self.factor = int(masked.tokenizer["factor"])
        self.max_frames = int(masked.config.model.max_tokens) * self.factor

    @classmethod
    def load(cls, path: str | os.PathLike, tokenizer: str | os.PathLike | None = None, lengths: Generator | None = None,
             fit: FitConfig | None = None, encoder=None, decoding: dict | None = None) -> MaskedGenerator:  # fmt: skip
        """`tokenizer`: its file (default: `find_tokenizer`; checked by its sha256).
        `lengths`: the paper-model Generator whose length model and body are used (default: the bundled one).
        `fit`: the body fit (default: `lengths`' own)."""
        p = Path(path)
        masked = load_masked(p)
        tok_path = Path(tokenizer) if tokenizer is not None else find_tokenizer(p, masked.tokenizer)
        masked.check_tokenizer(tok_path)
        enc = encoder if encoder is not None else MiniLMSentenceEncoder()
        if enc.identity != masked.text_encoder["identity"]:
            raise ValueError(f"{p}: trained with sentence encoder {masked.text_encoder['identity']!r}, not "
                             f"{enc.identity!r}")  # fmt: skip
        gen = lengths if lengths is not None else Generator.load()
        return cls(masked, load_tokenizer(tok_path), enc, gen, gen.fit if fit is None else fit,
                   f"{p.name} (masked, tokenizer {tok_path.name})", decoding)  # fmt: skip

    def _frames(self, sentence: str, total: int | None) -> int:
        n = total if total is not None else self.lengths.planned_frames(sentence)
        return int(max(1, min(n, self.max_frames)))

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
        """One take per sentence (`seeds`: one seed per sentence; default `seed` for all). `split` and `lexicon`
        are accepted for `Generator`'s callers and do nothing here (module docstring); `initial_poses` is refused."""
        if isinstance(sentences, str):
            raise ValueError("generate_batch takes a list of sentences")
        if initial_poses is not None:
            raise ValueError("the masked generator starts from its own pose: it takes no initial pose")
        if batch_size < 1:
            raise ValueError(f"batch_size must be at least 1, got {batch_size}")
        seeds = [int(seed)] * len(sentences) if seeds is None else [int(s) for s in seeds]
        if len(seeds) != len(sentences):
            raise ValueError(f"{len(seeds)} seeds for {len(sentences)} sentences")
        if seconds is not None and frames is not None:
            raise ValueError("give seconds or frames, not both")
        if seconds is not None and not (np.isfinite(seconds) and 0 < seconds <= MAX_SECONDS):
            raise ValueError(f"seconds must be in (0, {MAX_SECONDS}], got {seconds}")
        total = frames if frames is not None else (max(1, round(seconds * self.fps)) if seconds is not None else None)
        requests = [
            GenerationRequest(s, frames=total, start=ORIGIN if starts is None else starts[i], seed=seeds[i])
            for i, s in enumerate(sentences)
        ]
        return self.run(requests, batch_size=batch_size)

    def run(
        self,
        requests: Sequence[GenerationRequest],
        batch_size: int = 32,
        progress: bool = False,
        on_batch: Callable[[int], None] | None = None,
    ) -> list[Generation]:
        """`Generator.run` for this family: one take per request, `batch_size` at a time in order (a take depends on
        its seed only). A request's `split` and `lexicon` do nothing here (module docstring); an `initial_pose` is
        refused."""
        if isinstance(requests, (str, GenerationRequest)):
            raise ValueError("run takes a list of GenerationRequests")
        if batch_size < 1:
            raise ValueError(f"batch_size must be at least 1, got {batch_size}")
        if any(r.initial_pose is not None for r in requests):
            raise ValueError("the masked generator starts from its own pose: it takes no initial pose")
        texts = [validate_sentence(r.sentence) for r in requests]
        seeds = [int(r.seed) for r in requests]
        n_frames = [self._frames(s, r.frames) for s, r in zip(texts, requests, strict=True)]
        out: list[Generation] = []
        bones = self.lengths.bone_lengths() if self.fit is not None else None
        for a in range(0, len(texts), batch_size):
            idx = range(a, min(a + batch_size, len(texts)))
            vectors = torch.from_numpy(np.asarray(self.encoder.encode([texts[i] for i in idx]), np.float32))
            tokens = [tokens_for_frames(n_frames[i], self.factor, self.masked.config.model.max_tokens) for i in idx]
            codes = self.masked.model.sample(vectors, tokens, [seeds[i] for i in idx], **self.decoding)
            for i, c in zip(idx, codes, strict=True):
                raw = self.tokenizer.detokenize(c.numpy(), n_frames[i])
                pos = from_features(raw, *requests[i].start)
                if bones is not None:
                    pos = fit_motion(pos, bones, self.fps, self.fit)
                segs = [{"start": 0, "end": len(raw), "upper": texts[i], "lower": texts[i]}]
                out.append(Generation(texts[i], np.asarray(pos, np.float32), self.fps, raw, segs, self.model_id,
                                      seeds[i]))  # fmt: skip
            if on_batch is not None:
                on_batch(len(idx))
        return out

    def fit_body(self, positions: np.ndarray, config: FitConfig = DEFAULT_FIT) -> np.ndarray:
        """(T, 21, 3) positions fitted as `run` fits them: to the length Generator's rigid body, feet planted."""
        return fit_motion(positions, self.lengths.bone_lengths(), self.fps, config)

    def generate(self, sentence: str, seconds: float | None = None, frames: int | None = None, seed: int = 0,
                 split: bool = True, lexicon: bool = True) -> Generation:  # fmt: skip
        return self.generate_batch([sentence], seconds=seconds, frames=frames, seed=seed)[0]
