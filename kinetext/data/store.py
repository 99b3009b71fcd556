"""The dataset store on disk (docs/design.md section 3): clip arrays concatenated, an index, statistics.

Layout of a store directory:
  features.npy   (total_frames, 64) float32      positions.npy (total_frames, 21, 3) float32 mm
  contacts.npy   (total_frames, 4) uint8          index.json    {"version", "fps", "source", "clips": [...]}
  stats.npz      mean/std per feature channel, from the training split only
  skipped.json   every clip not kept, with its reason
Writes are atomic: the whole directory is written beside the target and swapped in with os.replace.
Opening memory-maps the arrays.
"""

from __future__ import annotations

import json
import math
import os
import shutil
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path

import numpy as np

from kinetext.atomic import claim, remove_stale_temps
from kinetext.motion.contacts import ContactConfig, foot_contacts
from kinetext.motion.representation import FEATURE_DIM, to_features
from kinetext.skeleton import NUM_JOINTS

STORE_VERSION = 1
VALID_SPLITS = ("train", "val", "test", "test_novel", "test_kitml")  # test_kitml: KIT-ML human sentences
VALID_KINDS = ("single", "sequential", "superimposed")
MIN_STD = 1e-3  # channels flatter than this (e.g. constant) are normalised with std 1


class StoreFormatError(ValueError):
    """A dataset store is missing, incomplete or inconsistent; the message names the file and field."""


_FIELD_TYPES: dict[str, type] = {"id": str, "source_file": str, "sentences": list, "split": str, "start": int,
                                 "frames": int, "test_sentences": list, "labels": dict, "synthesised": bool,
                                 "kind": str, "segments": list, "source_ids": list}  # fmt: skip
_TYPE_NAMES = {str: "a string", list: "a list", int: "a whole number", dict: "an object", bool: "true or false"}
MAX_INDEX_BYTES = 256 << 20  # index.json of 100,000 clips is ~100 MB


def _first_line(e: BaseException) -> str:
    return (str(e).splitlines() or [type(e).__name__])[0][:200]


def _regular(path: Path, max_bytes: int | None = None) -> None:
    from kinetext.io.textfile import require_regular

    try:
        require_regular(path, "store file", max_bytes)
    except ValueError as e:
        raise StoreFormatError(str(e)) from None


def _read_json(path: Path, max_bytes: int):
    from kinetext.io.textfile import read_utf8

    try:
        return json.loads(read_utf8(path, "store file", max_bytes))
    except json.JSONDecodeError as e:
        raise StoreFormatError(f"{path}: line {e.lineno}: invalid JSON ({e.msg})") from None
    except RecursionError:
        raise StoreFormatError(f"{path}: JSON nested too deeply") from None
    except ValueError as e:  # not UTF-8, too large, not a regular file, a 5,000-digit number
        raise StoreFormatError(_first_line(e) if str(path) in str(e) else f"{path}: {_first_line(e)}") from None


def _load_array(path: Path, mode: str | None) -> np.ndarray:
    """A store array, memory-mapped; a truncated file or a bad header is one StoreFormatError naming it."""
    _regular(path)
    try:
        a = np.load(path, mmap_mode=mode, allow_pickle=False)
    except Exception as e:  # numpy: ValueError ("mmap length is greater than file size"), OSError, EOFError...
        msg = _first_line(e)
        if "mmap length" in msg or "cannot reshape" in msg:
            msg = "the file is shorter than its header says (truncated?)"
        raise StoreFormatError(f"{path}: not a readable .npy array: {msg}") from None
    if not isinstance(a, np.ndarray) or a.dtype.kind not in "fiub":
        raise StoreFormatError(f"{path}: not a numeric .npy array")
    return a


@dataclass
class ClipRecord:
    """One clip of the store. `start`/`frames` locate its rows in the arrays (filled in by `write`)."""

    id: str
    source_file: str
    sentences: list[str]
    split: str
    start: int = 0
    frames: int = 0
    test_sentences: list[str] = field(default_factory=list)
    labels: dict = field(default_factory=dict)
    synthesised: bool = False
    kind: str = "single"
    segments: list[dict] = field(default_factory=list)  # {start, end, sentence} in clip frames
    source_ids: list[str] = field(default_factory=list)  # source clips it is made of (itself if empty)
    source: str = ""  # the dataset it comes from ("bandai", "cmu", ...); older stores: the store's source

    @staticmethod
    def from_dict(d: dict, where: str = "index.json") -> ClipRecord:
        if not isinstance(d, dict):
            raise StoreFormatError(f"{where}: a clip must be a JSON object, got {type(d).__name__}")
        names = {f.name for f in fields(ClipRecord)}
        for key in ("id", "source_file", "sentences", "split", "start", "frames"):
            if key not in d:
                raise StoreFormatError(f"{where}: clip {str(d.get('id', '?'))[:60]!r} lacks field {key!r}")
        for key, kind in _FIELD_TYPES.items():
            v = d.get(key)
            if key in d and (not isinstance(v, kind) or (kind is int and isinstance(v, bool))):
                raise StoreFormatError(
                    f"{where}: clip {str(d['id'])[:60]!r}: field {key!r} must be {_TYPE_NAMES[kind]}, "
                    f"got {str(v)[:40]!r}"
                )
        for key in ("sentences", "test_sentences"):
            if key in d and not all(isinstance(x, str) for x in d[key]):
                raise StoreFormatError(f"{where}: clip {d['id'][:60]!r}: field {key!r} must be a list of strings")
        return ClipRecord(**{k: v for k, v in d.items() if k in names})


@dataclass
class Stats:
    mean: np.ndarray  # (64,) float32
    std: np.ndarray  # (64,) float32, >= MIN_STD
    split: str = "train"  # the split they were computed from


def compute_stats(features: np.ndarray, rows: np.ndarray | None = None, split: str = "train") -> Stats:
    """Per-channel mean and std over the given rows (all rows when None)."""
    f = features if rows is None else features[rows]
    if len(f) == 0:
        raise ValueError(f"no frames in split {split!r} to compute normalisation statistics from")
    f64 = np.asarray(f, dtype=np.float64)
    mean = f64.mean(axis=0)
    std = f64.std(axis=0)
    std = np.where(std < MIN_STD, 1.0, std)
    return Stats(mean.astype(np.float32), std.astype(np.float32), split)


def _save_npy(path: Path, arr: np.ndarray) -> None:
    with open(path, "wb") as fh:
        np.save(fh, arr)


class DatasetStore:
    """A store opened for reading: arrays memory-mapped, clips as ClipRecord, statistics loaded."""

    def __init__(self, path: Path, index: dict, features, positions, contacts, stats: Stats, skipped: list):
        self.path = path
        self.version = int(index["version"])
        self.fps = float(index["fps"])
        self.source = str(index.get("source", ""))
        self.meta = {k: v for k, v in index.items() if k not in ("clips",)}
        self.clips: list[ClipRecord] = [ClipRecord.from_dict(c, str(path / "index.json")) for c in index["clips"]]
        for c in self.clips:
            if not c.source and "," not in self.source:
                c.source = self.source
        self.features = features
        self.positions = positions
        self.contacts = contacts
        self.stats = stats
        self.skipped = skipped
        self._by_id = {c.id: i for i, c in enumerate(self.clips)}

    # ---- reading -------------------------------------------------------------------------------------
    @staticmethod
    def open(path: str | Path, mmap: bool = True) -> DatasetStore:
        p = Path(path)
        index_file = p / "index.json"
        if not index_file.exists():
            raise StoreFormatError(f"{p}: not a dataset store (no index.json; run `kinetext prepare`)")
        index = _read_json(index_file, MAX_INDEX_BYTES)
        if not isinstance(index, dict):
            raise StoreFormatError(f"{index_file}: must hold a JSON object, got {type(index).__name__}")
        for key in ("version", "fps", "clips"):
            if key not in index:
                raise StoreFormatError(f"{index_file}: lacks field {key!r}")
        version, fps = index["version"], index["fps"]
        if isinstance(version, bool) or not isinstance(version, int):
            raise StoreFormatError(f"{index_file}: field 'version' must be a whole number, got {str(version)[:40]!r}")
        if version > STORE_VERSION:
            raise StoreFormatError(f"{index_file}: store version {version} is newer than {STORE_VERSION}")
        if isinstance(fps, bool) or not isinstance(fps, int | float) or not (math.isfinite(fps) and 0 < fps <= 1000):
            raise StoreFormatError(f"{index_file}: field 'fps' must be a number in (0, 1000], got {str(fps)[:40]!r}")
        if not isinstance(index["clips"], list):
            raise StoreFormatError(f"{index_file}: field 'clips' must be a list, got {type(index['clips']).__name__}")
        mode = "r" if mmap else None
        arrays = {}
        for name in ("features", "positions", "contacts"):
            f = p / f"{name}.npy"
            if not f.exists():
                raise StoreFormatError(f"{p}: missing {name}.npy")
            arrays[name] = _load_array(f, mode)
        stats_file = p / "stats.npz"
        if not stats_file.exists():
            raise StoreFormatError(f"{p}: missing stats.npz")
        try:
            _regular(stats_file, MAX_INDEX_BYTES)
            with np.load(stats_file, allow_pickle=False) as z:
                stats = Stats(
                    np.asarray(z["mean"], np.float32), np.asarray(z["std"], np.float32),
                    str(z["split"]) if "split" in z else "train",
                )  # fmt: skip
        except (OSError, ValueError, KeyError, EOFError) as e:
            raise StoreFormatError(f"{stats_file}: not a readable statistics file ({_first_line(e)})") from None
        for name, v in (("mean", stats.mean), ("std", stats.std)):
            if v.shape != (FEATURE_DIM,):
                raise StoreFormatError(f"{stats_file}: '{name}' has shape {v.shape}, expected ({FEATURE_DIM},)")
            if not np.isfinite(v).all():
                raise StoreFormatError(f"{stats_file}: '{name}' holds non-finite values")
        if not (stats.std > 0).all():
            raise StoreFormatError(f"{stats_file}: 'std' must be positive")
        skipped_file = p / "skipped.json"
        skipped = _read_json(skipped_file, MAX_INDEX_BYTES) if skipped_file.exists() else []
        store = DatasetStore(p, index, arrays["features"], arrays["positions"], arrays["contacts"], stats, skipped)
        store._validate()
        return store

    def _validate(self) -> None:
        n = self.features.shape[0]
        if self.features.ndim != 2 or self.features.shape[1] != FEATURE_DIM:
            raise StoreFormatError(f"{self.path}/features.npy: shape {self.features.shape}, expected (N, 64)")
        if self.positions.shape != (n, NUM_JOINTS, 3):
            raise StoreFormatError(f"{self.path}/positions.npy: shape {self.positions.shape}, expected ({n}, 21, 3)")
        if self.contacts.shape[0] != n:
            raise StoreFormatError(f"{self.path}/contacts.npy: {self.contacts.shape[0]} rows, features have {n}")
        for c in self.clips:
            if c.start < 0 or c.frames < 1 or c.start + c.frames > n:
                raise StoreFormatError(f"{self.path}/index.json: clip {c.id!r} rows {c.start}+{c.frames} out of {n}")

    def __len__(self) -> int:
        return len(self.clips)

    def _i(self, clip: int | str) -> int:
        if isinstance(clip, str):
            try:
                return self._by_id[clip]
            except KeyError:
                raise KeyError(f"{self.path}: no clip with id {clip!r}") from None
        return int(clip)

    def record(self, clip: int | str) -> ClipRecord:
        return self.clips[self._i(clip)]

    def _rows(self, clip: int | str) -> slice:
        c = self.clips[self._i(clip)]
        return slice(c.start, c.start + c.frames)

    def clip_features(self, clip: int | str) -> np.ndarray:
        """(frames, 64) float32 raw (unnormalised) features of a clip (a memory-mapped view)."""
        return self.features[self._rows(clip)]

    def clip_positions(self, clip: int | str) -> np.ndarray:
        """(frames, 21, 3) float32 global positions in mm."""
        return self.positions[self._rows(clip)]

    def clip_contacts(self, clip: int | str) -> np.ndarray:
        """(frames, 4) uint8 foot contacts (LA, LF, RA, RF)."""
        return self.contacts[self._rows(clip)]

    def split(self, name: str) -> list[int]:
        """Indices of the clips in a split (train/val/test/test_novel/test_kitml)."""
        if name not in VALID_SPLITS:
            raise ValueError(f"unknown split {name!r} (known: {', '.join(VALID_SPLITS)})")
        return [i for i, c in enumerate(self.clips) if c.split == name]

    def normalise(self, features: np.ndarray) -> np.ndarray:
        return ((np.asarray(features, dtype=np.float32) - self.stats.mean) / self.stats.std).astype(np.float32)

    def denormalise(self, features: np.ndarray) -> np.ndarray:
        return (np.asarray(features, dtype=np.float32) * self.stats.std + self.stats.mean).astype(np.float32)

    # ---- writing -------------------------------------------------------------------------------------
    @staticmethod
    def write(
        path: str | Path,
        records: Sequence[ClipRecord],
        positions: Sequence[np.ndarray],
        fps: float,
        source: str,
        skipped: Sequence[dict] = (),
        features: Sequence[np.ndarray] | None = None,
        contacts: Sequence[np.ndarray] | None = None,
        contact_config: ContactConfig | None = None,
        extra: dict | None = None,
    ) -> DatasetStore:
        """Write a store atomically and return it opened. `positions[i]` is clip i at `fps` (mm, floor y = 0).

        Features and contacts are computed when not given. `start`/`frames` of the records are filled in.
        Statistics come from the 'train' clips; a store without any (e.g. a tiny test set) uses all clips
        and says so in stats.npz ('split': 'all')."""
        out = Path(path)
        if len(records) != len(positions):
            raise ValueError(f"{len(records)} records but {len(positions)} position arrays")
        if not records:
            raise ValueError(f"{out}: no clips to write (every clip was skipped?)")
        seen: set[str] = set()
        for r in records:
            if r.id in seen:
                raise ValueError(f"duplicate clip id {r.id!r}")
            seen.add(r.id)
            if r.split not in VALID_SPLITS:
                raise ValueError(f"clip {r.id!r}: split must be one of {VALID_SPLITS}, got {r.split!r}")
            if r.kind not in VALID_KINDS:
                raise ValueError(f"clip {r.id!r}: kind must be one of {VALID_KINDS}, got {r.kind!r}")
        pos = [np.asarray(p, dtype=np.float32) for p in positions]
        feats = [to_features(p) for p in pos] if features is None else [np.asarray(f, np.float32) for f in features]
        cfg = contact_config or ContactConfig()
        cons = [foot_contacts(p, fps, cfg) for p in pos] if contacts is None else list(contacts)
        start = 0
        recs = []
        for r, p, f, c in zip(records, pos, feats, cons, strict=True):
            if p.shape[1:] != (NUM_JOINTS, 3) or f.shape != (len(p), FEATURE_DIM) or len(c) != len(p):
                raise ValueError(f"clip {r.id!r}: inconsistent shapes {p.shape}, {f.shape}, {np.shape(c)}")
            d = asdict(r)
            if not d["source"]:
                del d["source"]  # single-source stores: the store's source (keeps older stores' bytes)
            d["start"], d["frames"] = start, int(len(p))
            recs.append(d)
            start += len(p)
        all_f = np.concatenate(feats, axis=0)
        train_rows = np.concatenate(
            [np.arange(d["start"], d["start"] + d["frames"]) for d in recs if d["split"] == "train"] or [[]]
        ).astype(np.int64)
        stats = compute_stats(all_f, train_rows, "train") if len(train_rows) else compute_stats(all_f, None, "all")
        index = {"version": STORE_VERSION, "fps": float(fps), "source": source, **(extra or {}), "clips": recs}

        out.parent.mkdir(parents=True, exist_ok=True)
        check_replaceable(out)
        remove_stale_work(out)
        work = claim(out, ".tmp", "dir")  # an owned, unique folder beside `out`; its owner record says whose
        tmp = work.path
        try:
            _save_npy(tmp / "features.npy", all_f)
            _save_npy(tmp / "positions.npy", np.concatenate(pos, axis=0))
            _save_npy(tmp / "contacts.npy", np.concatenate(cons, axis=0).astype(np.uint8))
            with open(tmp / "stats.npz", "wb") as fh:
                np.savez(fh, mean=stats.mean, std=stats.std, split=np.array(stats.split))
            (tmp / "skipped.json").write_text(json.dumps(list(skipped), indent=1))
            (tmp / "index.json").write_text(json.dumps(index, indent=1))
            os.chmod(tmp, 0o755)
            _swap_in(tmp, out)
        except BaseException as e:
            work.discard()
            if isinstance(e, OSError) and str(out) not in str(e):  # disk full: "[Errno 28]" names no file
                msg = f"cannot write the dataset store {out}: {e.strerror or _first_line(e)}"
                raise (OSError(e.errno, msg) if e.errno else OSError(msg)) from None
            raise
        work.release()
        return DatasetStore.open(out)


def store_identity(store: DatasetStore) -> dict:
    """What identifies a store's content for provenance: its path, fps, clip and frame counts, and SHA-256 of
    index.json and stats.npz (the clips, sentences, splits and normalisation)."""
    import hashlib

    def digest(name: str) -> str | None:
        try:
            return hashlib.sha256((Path(store.path) / name).read_bytes()).hexdigest()
        except OSError:  # a store object without its files (tests, in-memory stores)
            return None

    return {
        "path": str(store.path),
        "fps": float(store.fps),
        "clips": len(store.clips),
        "frames": int(store.features.shape[0]),
        "index_sha256": digest("index.json"),
        "stats_sha256": digest("stats.npz"),
    }


STORE_FILES = ("features.npy", "positions.npy", "contacts.npy", "index.json", "stats.npz", "skipped.json")


def training_vocabulary(store: DatasetStore) -> dict[str, int]:
    """{word: training sentences holding it} over the training split's sentences (`text.words.word_counts`): the
    words generation reads as known (`text.lexicon`)."""
    from kinetext.text.words import word_counts

    return word_counts(s for ci in store.split("train") for s in store.clips[ci].sentences)


def check_replaceable(out: Path) -> None:
    """Refuse (FileExistsError) to replace `out` unless it is absent, an empty folder, or a dataset store holding
    nothing but a store's own files: replacing a folder deletes everything in it."""
    if not (out.exists() or out.is_symlink()):
        return
    if out.is_symlink() or not out.is_dir():
        raise FileExistsError(f"{out}: exists and is not a folder; refusing to replace it")
    entries = sorted(p.name for p in out.iterdir())
    if not entries:
        return
    try:  # bounded and regular files only: a FIFO index.json would hang, /dev/zero read without end
        index = _read_json(out / "index.json", MAX_INDEX_BYTES)
        is_store = isinstance(index, dict) and {"version", "fps", "clips"} <= set(index)
    except (OSError, ValueError):
        is_store = False
    if not is_store:
        raise FileExistsError(
            f"{out}: exists and is not a dataset store ({len(entries)} entries, e.g. {', '.join(entries[:3])}); "
            "refusing to replace it: choose another --out or empty it"
        )
    other = [n for n in entries if n not in STORE_FILES]
    if other:
        raise FileExistsError(
            f"{out}: is a dataset store but also holds {len(other)} other file(s) ({', '.join(other[:5])}) that "
            "replacing it would delete; move them away or choose another --out"
        )


def remove_stale_work(out: Path) -> list[Path]:
    """Remove what an earlier `write` of `out` left when it was killed (SIGKILL runs no cleanup): its owned work
    folders, by their owner records (`kinetext.atomic.remove_stale_temps`), and a displaced old store is put back
    where the kill left `out` missing. Folders without a record, whatever their names, are never touched."""
    return remove_stale_temps(out.parent, [out.name])


def _swap_in(tmp: Path, out: Path) -> None:
    """Replace directory `out` by `tmp`: the old store stays complete until the new one is in place."""
    if not out.exists():
        os.replace(tmp, out)
        return
    check_replaceable(out)
    if not any(out.iterdir()):
        out.rmdir()
        os.replace(tmp, out)
        return
    old = claim(out, ".old", "old")  # owned: a kill between the renames leaves it to be put back by the rerun
    os.replace(out, old.path)
    os.replace(tmp, out)
    shutil.rmtree(old.path, ignore_errors=True)
    old.release()
