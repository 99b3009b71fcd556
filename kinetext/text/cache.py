"""Word features on disk, computed once per (encoder identity, sentence) and memory-mapped on reading.

Layout: `ROOT/<sha256(identity + dtype)[:16]>/` holds `identity.json` (the full identity, dim, dtype), append-only
shards `shard-NNNNNN.npy` of shape (words, K) and `index.json` mapping each sentence to (shard, first row, words).
Every file is written to a temp file, fsync'd and os.replace'd (`kinetext.atomic`); writers serialise on an flock,
so an interrupted or concurrent run never leaves an index that points at missing rows. A different identity is a
different folder: stale features are never reused.
"""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import json
import os
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np

from kinetext.atomic import atomic_path, atomic_write_text
from kinetext.text.encoders import TextEncoder

CACHE_FORMAT_VERSION = 1
DTYPES = ("float32", "float16")
PRIVATE = None  # files keep tempfile.mkstemp's owner-only mode (0o600), as they always have


def cache_key(identity: str, dtype: str = "float32") -> str:
    return hashlib.sha256(f"{identity}\0{dtype}\0{CACHE_FORMAT_VERSION}".encode()).hexdigest()[:16]


class FeatureCache:
    """`get(sentences)` -> one (words, K) float32 array each, computing (in batches) only the sentences not on disk.

    Arrays come back as read-only memory-mapped views when dtype is float32 (copy them to write); float16 caches
    halve the disk and return float32 copies.
    """

    def __init__(
        self, root: str | os.PathLike, encoder: TextEncoder, *, dtype: str = "float32", chunk: int = 1024
    ) -> None:
        if dtype not in DTYPES:
            raise ValueError(f"cache dtype must be one of {DTYPES}, got {dtype!r}")
        if chunk < 1:
            raise ValueError(f"chunk must be >= 1, got {chunk}")
        self.encoder = encoder
        self.dtype = dtype
        self.chunk = chunk  # sentences per shard (the encoder batches within it)
        self.root = Path(root).expanduser()
        self.dir = self.root / cache_key(encoder.identity, dtype)
        self.dir.mkdir(parents=True, exist_ok=True)
        meta = {"identity": encoder.identity, "dim": encoder.dim, "dtype": dtype, "format": CACHE_FORMAT_VERSION}
        meta_file = self.dir / "identity.json"
        if meta_file.exists():
            found = json.loads(meta_file.read_text(encoding="utf-8"))
            if found != meta:
                raise ValueError(f"{meta_file}: cache folder belongs to {found.get('identity')!r}, not this encoder")
        else:
            atomic_write_text(meta_file, json.dumps(meta, indent=1), mode=PRIVATE, fsync=True)
        self._shards: dict[str, np.ndarray] = {}
        self._entries: dict[str, tuple[str, int, int]] = {}
        self._index_mtime: int | None = None
        self._reload()

    # -- index ------------------------------------------------------------------------------------------------
    @property
    def _index_file(self) -> Path:
        return self.dir / "index.json"

    def _reload(self) -> None:
        f = self._index_file
        if not f.exists():
            return
        mtime = f.stat().st_mtime_ns
        if mtime == self._index_mtime:
            return
        data = json.loads(f.read_text(encoding="utf-8"))
        self._entries = {s: (e[0], int(e[1]), int(e[2])) for s, e in data["entries"].items()}
        self._index_mtime = mtime

    @contextlib.contextmanager
    def _locked(self) -> Iterator[None]:
        with open(self.dir / ".lock", "a") as fh:
            fcntl.flock(fh, fcntl.LOCK_EX)
            try:
                yield
            finally:
                fcntl.flock(fh, fcntl.LOCK_UN)

    def __len__(self) -> int:
        self._reload()
        return len(self._entries)

    def __contains__(self, sentence: object) -> bool:
        self._reload()
        return sentence in self._entries

    # -- reading ----------------------------------------------------------------------------------------------
    def _shard(self, name: str) -> np.ndarray:
        arr = self._shards.get(name)
        if arr is None:
            arr = np.load(self.dir / name, mmap_mode="r")
            self._shards[name] = arr
        return arr

    def _read(self, sentence: str) -> np.ndarray:
        name, start, n = self._entries[sentence]
        rows = self._shard(name)[start : start + n]
        return rows if self.dtype == "float32" else rows.astype(np.float32)

    # -- the API ----------------------------------------------------------------------------------------------
    def get(self, sentences: list[str], progress: Callable[[int], None] | None = None) -> list[np.ndarray]:
        """Features for each sentence, in order; `progress(n)` is called after each computed shard of n sentences."""
        self._reload()
        missing = list(dict.fromkeys(s for s in sentences if s not in self._entries))
        for b in range(0, len(missing), self.chunk):
            part = missing[b : b + self.chunk]
            self._add(part, self.encoder.encode(part))
            if progress is not None:
                progress(len(part))
        return [self._read(s) for s in sentences]

    def _add(self, sentences: list[str], feats: list[np.ndarray]) -> None:
        dim = self.encoder.dim
        for s, f in zip(sentences, feats, strict=True):
            if f.ndim != 2 or f.shape[1] != dim:
                raise ValueError(f"encoder gave shape {f.shape} for {s!r}, expected (words, {dim})")
        rows = np.concatenate(feats, axis=0).astype(self.dtype, copy=False)
        with self._locked():
            self._index_mtime = None
            self._reload()
            n = len(list(self.dir.glob("shard-*.npy")))
            name = f"shard-{n:06d}.npy"
            while (self.dir / name).exists():
                n += 1
                name = f"shard-{n:06d}.npy"
            with atomic_path(self.dir / name, suffix=".tmp", mode=PRIVATE, fsync=True) as tmp, open(tmp, "wb") as fh:
                np.save(fh, rows)
            start = 0
            for s, f in zip(sentences, feats, strict=True):
                self._entries.setdefault(s, (name, start, f.shape[0]))
                start += f.shape[0]
            data = {"identity": self.encoder.identity, "entries": {s: list(e) for s, e in self._entries.items()}}
            atomic_write_text(self._index_file, json.dumps(data, ensure_ascii=False), mode=PRIVATE, fsync=True)
            self._index_mtime = self._index_file.stat().st_mtime_ns


def default_cache_dir() -> Path:
    """$KINETEXT_TEXT_CACHE, else ~/.cache/kinetext/text-features: keyed by sentence, so shared by all stores
    (not inside a store, which `prepare` replaces as a whole)."""
    env = os.environ.get("KINETEXT_TEXT_CACHE")
    return Path(env).expanduser() if env else Path.home() / ".cache" / "kinetext" / "text-features"


WordFeatures = Callable[[list[str]], list[np.ndarray]]  # sentences -> one (words, K) array each


def text_features(spec: str, cache_dir: str | os.PathLike | None) -> tuple[WordFeatures, dict]:
    """The cached word features of the encoder a spec names, and the encoder's description for checkpoints."""
    from kinetext.text.encoders import make_encoder

    if cache_dir is None:
        cache_dir = default_cache_dir()
    encoder = make_encoder(spec)
    cache = FeatureCache(cache_dir, encoder)
    return cache.get, {"spec": spec, "identity": encoder.identity, "dim": int(encoder.dim)}
