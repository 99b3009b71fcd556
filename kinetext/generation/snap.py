"""Sentence snapping (kinetext's; docs/generation.md "Sentence snapping"): each clause is read as the training
sentence nearest to it, so that a wording the model never saw is generated as the corpus's nearest wording of it.

Why: both families read a clause through text features the training sentences covered; a new wording lands off
them and the model reads it badly. On fresh set A (240 sentences written apart from the project; the user's road,
seeds 0-4) the bundled paper model passed the judge 37.9 % of the time with its clauses as written and 50.8 %
snapped, the cpu-v3 token generator 31.7 % and 43.7 %; on the blind sets B and C the paper model 40.4 / 44.0 ->
52.9 / 52.0 %; on the corpus's own phrasings (validation) 71 -> 70 % (docs/generation.md has the table).

Nearest by cosine between sided MiniLM sentence vectors (`kinetext.models.masked.SidedSentenceEncoder`: the side a
sentence names is half of its vector, so "turns left" snaps to a left turn); a bank sentence's left/right mirror
image is searched too (its vector is a linear map of the sentence's, `mirrored`; its text
`kinetext.text.words.mirror_sentence`). The bank is a local file built from a store by `kinetext sentence-bank`
(it holds the training sentences verbatim, so it is built on the user's machine and never shipped), found by the
digest of the model's training vocabulary (`bank_path`): a model finds the bank of the store it was trained on.
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

import numpy as np
import torch

from kinetext.models.fileformat import CheckpointError, FileFormat, read_tensors, weights_digest

BANK_FILE = FileFormat(
    "kinetext-sentence-bank", 1, noun="sentence bank", version_noun="sentence bank", regular="sentence bank",
    required=("encoder", "texts", "vocabulary_sha256", "vectors_sha256"),
)  # fmt: skip
BANK_ENV = "KINETEXT_SENTENCE_BANK"


def vocabulary_digest(vocabulary: dict[str, int]) -> str:
    """sha256 of a training vocabulary ({word: sentences}), the key a model and its bank share."""
    return hashlib.sha256(json.dumps(sorted(vocabulary.items())).encode()).hexdigest()


def bank_dir() -> Path:
    return Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "kinetext" / "sentence-banks"


def bank_path(vocabulary: dict[str, int]) -> Path:
    """Where the bank of the store whose training vocabulary is `vocabulary` lives ($KINETEXT_SENTENCE_BANK, when
    set, names one file for every model)."""
    if os.environ.get(BANK_ENV):
        return Path(os.environ[BANK_ENV])
    return bank_dir() / f"{vocabulary_digest(vocabulary)[:16]}.safetensors"


def mirrored(vectors: np.ndarray, side_scale: float) -> np.ndarray:
    """The sided vectors [v(m), s (v(m) - v(s))] of the mirror images m of sentences whose sided vectors are
    [v(s), s (v(s) - v(m))]: [a - d / s, -d] (`SidedSentenceEncoder`)."""
    h = vectors.shape[1] // 2
    a, d = vectors[:, :h], vectors[:, h:]
    return np.concatenate([a - d / side_scale, -d], axis=1)


class SentenceBank:
    """Training sentences, their encoder's vectors (held once, as (D, N) columns), the encoder's identity, the
    digest of the training vocabulary they come from, and the sided encoder's scale (None: no mirror search)."""

    def __init__(self, texts: list[str], vectors: np.ndarray, encoder: str, vocabulary_sha256: str,
                 side_scale: float | None = None) -> None:  # fmt: skip
        v = np.asarray(vectors, np.float32)
        if v.ndim != 2 or len(v) != len(texts) or not len(v):
            raise ValueError(f"a sentence bank needs one vector per text, got {v.shape} for {len(texts)} texts")
        if side_scale is not None and v.shape[1] % 2:
            raise ValueError(f"a sided bank needs an even vector width, got {v.shape[1]}")
        self.texts, self.encoder = texts, encoder
        self.vocabulary_sha256, self.side_scale = vocabulary_sha256, side_scale
        self._columns = torch.from_numpy(v.T.copy())  # (D, N): a query row times it reads the bank once, in order
        self._norm = np.maximum(np.linalg.norm(v, axis=1), 1e-12)
        if side_scale is not None:
            self._mirror_norm = np.maximum(np.linalg.norm(mirrored(v, side_scale), axis=1), 1e-12)

    @property
    def vectors(self) -> np.ndarray:
        """(N, D) float32 (a view of the columns)."""
        return self._columns.numpy().T

    def _dot(self, rows: np.ndarray) -> np.ndarray:
        """rows (B, D) times the bank: (B, N) dot products (torch's product: 2x numpy's on a (D, N) bank)."""
        return (torch.from_numpy(np.ascontiguousarray(rows, np.float32)) @ self._columns).numpy()

    def nearest(self, vectors: np.ndarray) -> list[tuple[str, float]]:
        """(B, D) sentence vectors -> the nearest bank sentence (or mirror image) of each and its cosine. A mirror
        image's cosine comes from the bank's own rows (the mirror is linear: [a, d] -> [a - d/s, -d], so its dot
        with [u, w] is a.u - d.(u/s + w)): only the sentences' vectors are held."""
        from kinetext.text.words import mirror_sentence

        v = np.asarray(vectors, np.float32)
        unit = v / np.maximum(np.linalg.norm(v, axis=1, keepdims=True), 1e-12)
        mirror = None
        if self.side_scale is None:
            sims = self._dot(unit) / self._norm
        else:  # both queries in one product: the bank is read from memory once
            h = v.shape[1] // 2
            query = np.concatenate([unit[:, :h], -unit[:, :h] / self.side_scale - unit[:, h:]], axis=1)
            both = self._dot(np.concatenate([unit, query]))
            sims, mirror = both[: len(v)] / self._norm, both[len(v) :] / self._mirror_norm
        out = []
        for i in range(len(v)):
            j = int(sims[i].argmax())
            if mirror is not None and mirror[i].max() > sims[i, j]:
                k = int(mirror[i].argmax())
                out.append((mirror_sentence(self.texts[k]), float(mirror[i, k])))
            else:
                out.append((self.texts[j], float(sims[i, j])))
        return out


MIN_WORD_OVERLAP = 0.9  # a store whose training words are not the model's: another corpus, not its sentences


def word_overlap(a: dict[str, int], b: dict[str, int]) -> float:
    """Jaccard overlap of two vocabularies' word sets (0..1)."""
    union = set(a) | set(b)
    return len(set(a) & set(b)) / len(union) if union else 1.0


def build_bank(store, encoder, split: str = "train", vocabulary: dict[str, int] | None = None) -> SentenceBank:
    """The bank of a store's `split` sentences that say one thing: of captured clips (not the compositions the
    corpus synthesised) and one clause to the clause splitter (not "sits down, then stands up"), since what is
    snapped is one clause; encoded by `encoder` (a `SidedSentenceEncoder` for the mirror search) and keyed by
    `vocabulary`, the model's it is built for (default: the split's own). A store prepared by today's code from the
    data a model was trained on may word a few sentences differently from the model's (the phrasing bank changed):
    a vocabulary that shares less than MIN_WORD_OVERLAP of its words with the store's is refused."""
    from kinetext.data.store import training_vocabulary
    from kinetext.generation.clauses import split_clauses

    captured = [i for i in store.split(split) if store.clips[i].kind == "single" and not store.clips[i].synthesised]
    texts = sorted({s for i in captured for s in store.clips[i].sentences if split_clauses(s).is_single})
    if not texts:
        raise ValueError(f"{store.path}: split {split!r} has no sentences")
    own = training_vocabulary(store)
    if vocabulary is not None and word_overlap(own, vocabulary) < MIN_WORD_OVERLAP:
        raise ValueError(f"{store.path}: its training sentences share {word_overlap(own, vocabulary):.0%} of their "
                         f"words with the model's (at least {MIN_WORD_OVERLAP:.0%} needed): not the store it was "
                         "trained on")  # fmt: skip
    vectors = np.asarray(encoder.encode(texts), np.float32)
    return SentenceBank(texts, vectors, encoder.identity, vocabulary_digest(own if vocabulary is None else vocabulary),
                        getattr(encoder, "side_scale", None))  # fmt: skip


def _quantised(vectors: np.ndarray) -> dict[str, torch.Tensor]:
    """int8 rows with one float32 scale each (max |x| / 127): the vectors are only searched, and 1/254 of a row's
    largest component changes no nearest sentence that is not a near tie."""
    vectors = np.ascontiguousarray(vectors, np.float32)
    scale = np.maximum(np.abs(vectors).max(axis=1), 1e-12) / 127.0
    q = np.clip(np.rint(vectors / scale[:, None]), -127, 127).astype(np.int8)
    return {"q": torch.from_numpy(q), "scale": torch.from_numpy(scale.astype(np.float32))}


def save_bank(path: str | os.PathLike, bank: SentenceBank, store: dict | None = None) -> Path:
    """Write a bank atomically (the vectors int8 per row; the texts in the header)."""
    tensors = _quantised(bank.vectors)
    meta = {**BANK_FILE.head(), "encoder": bank.encoder, "texts": bank.texts,
            "vocabulary_sha256": bank.vocabulary_sha256, "side_scale": bank.side_scale,
            "vectors_sha256": weights_digest(tensors), "store": store}  # fmt: skip
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    return BANK_FILE.save(path, tensors, meta)


def load_bank(path: str | os.PathLike) -> SentenceBank:
    """A bank file; CheckpointError (one line, naming the file) when it is not one or does not check."""
    meta = BANK_FILE.read_header(path)
    tensors = read_tensors(path)
    if set(tensors) != {"q", "scale"} or weights_digest(tensors) != meta["vectors_sha256"]:
        raise CheckpointError(f"{path}: the vectors do not match the header's vectors_sha256")
    q, scale, texts = tensors["q"], tensors["scale"], meta["texts"]
    if q.dtype != torch.int8 or q.ndim != 2 or scale.shape != (len(q),) or not isinstance(texts, list):
        raise CheckpointError(f"{path}: not an int8 (N, D) bank with N scales and N texts")
    if len(texts) != len(q) or not all(isinstance(t, str) for t in texts):
        raise CheckpointError(f"{path}: {len(texts)} texts for {len(q)} vectors")
    side = meta.get("side_scale")
    try:
        return SentenceBank([str(t) for t in texts], q.numpy().astype(np.float32) * scale.numpy()[:, None],
                            str(meta["encoder"]), str(meta["vocabulary_sha256"]),
                            None if side is None else float(side))  # fmt: skip
    except (TypeError, ValueError) as e:
        raise CheckpointError(f"{path}: {e}") from None


class Snapper:
    """Clauses -> their nearest training sentences, through a bank and its encoder (loaded on first use)."""

    CACHE = 4096  # clauses remembered (a repeated sentence is not encoded again)

    def __init__(self, bank: SentenceBank, encoder=None) -> None:
        self.bank = bank
        self._encoder = encoder
        self._seen: dict[str, str] = {}

    @property
    def encoder(self):
        if self._encoder is None:
            from kinetext.models.masked import SidedSentenceEncoder

            self._encoder = SidedSentenceEncoder()
        if self._encoder.identity != self.bank.encoder:
            raise ValueError(f"the sentence bank was encoded by {self.bank.encoder!r}, not {self._encoder.identity!r}")
        return self._encoder

    def snap(self, clauses: list[str]) -> dict[str, str]:
        """{clause: the training sentence it is read as} for every distinct clause."""
        from kinetext.text.words import split_words

        def words(s: str) -> list[str]:
            return [w.lower() for w in split_words(s)]

        distinct = sorted(set(clauses) - set(self._seen))
        if distinct:
            found = self.bank.nearest(np.asarray(self.encoder.encode(distinct), np.float32))
            if len(self._seen) + len(distinct) > self.CACHE:
                self._seen.clear()
            # a bank sentence that differs only in case and punctuation is the clause itself: kept as typed
            self._seen.update({c: c if words(t) == words(c) else t for c, (t, _) in zip(distinct, found, strict=True)})
        return {c: self._seen[c] for c in clauses}


def find_snapper(vocabulary: dict[str, int] | None, encoder=None) -> tuple[Snapper | None, str]:
    """The snapper of a model trained on `vocabulary` (its bank at `bank_path`), or (None, why not)."""
    if not vocabulary:
        return None, "the model records no training vocabulary"
    path = bank_path(vocabulary)
    if not path.is_file():
        return None, f"no sentence bank at {path} (build one with `kinetext sentence-bank --data STORE`)"
    bank = load_bank(path)
    if bank.vocabulary_sha256 != vocabulary_digest(vocabulary):
        return None, f"{path}: built from another store's training sentences than the model's"
    return Snapper(bank, encoder), str(path)


def snap_plans(state: SnapState, plans: list, active: list[bool]) -> tuple[list, list[list[tuple[str, str]]]]:
    """Each active plan (`generation.clauses.ClausePlan`) with its clauses read as their nearest training
    sentences (one encoder call for all), and per plan the (clause, sentence) pairs that changed. The bank is
    looked for only when a plan is active."""
    from dataclasses import replace

    from kinetext.generation.clauses import Segment

    snapper = state.snapper() if any(active) else None
    if snapper is None:
        return list(plans), [[] for _ in plans]
    clauses = [t for p, on in zip(plans, active, strict=True) if on for s in p.segments for t in (s.upper, s.lower)]
    mapping = snapper.snap(clauses)
    out, changes = [], []
    for p, on in zip(plans, active, strict=True):
        if not on:
            out.append(p)
            changes.append([])
            continue
        segs = tuple(Segment(mapping[s.upper], mapping[s.lower]) if s.superimposed
                     else Segment(mapping[s.lower], mapping[s.lower]) for s in p.segments)  # fmt: skip
        out.append(replace(p, segments=segs))
        changes.append([(c, mapping[c]) for c in p.texts() if mapping[c] != c])
    return out, changes


class SnapState:
    """A generator's snapping: found on first use from the model's training vocabulary (`find_snapper`), once.
    `note`: where the bank is, or why there is none (the generate command says it)."""

    def __init__(self, vocabulary: dict[str, int] | None, enabled: bool = True, encoder=None) -> None:
        self.vocabulary, self.enabled, self._encoder = vocabulary, enabled, encoder
        self._snapper: Snapper | None = None
        self.note = "off" if not enabled else ""

    def snapper(self) -> Snapper | None:
        if self.enabled and not self.note:
            self._snapper, self.note = find_snapper(self.vocabulary, self._encoder)
        return self._snapper

    @property
    def active(self) -> bool:
        return self.snapper() is not None
