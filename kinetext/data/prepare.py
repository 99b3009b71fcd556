"""The `prepare` pipeline: motion files -> checked clips at the store fps -> a dataset store (+ summary).

Files are read in parallel (ProcessPoolExecutor over all cores, chunks of files per task); every clip is
resampled to the store rate, put on the floor (lowest foot joint over the clip at y = 0), and sanity-checked
(kinetext.motion.checks). Clips that fail a check or cannot be read are listed in skipped.json and in the
printed summary with their reasons; none is dropped silently.

Sources:
  bandai     Bandai-Namco Research Motiondataset 1/2 (`*/data/*.bvh` + `*.json` labels + `cfg/*_label.txt`);
             labels, sentences, splits and compositions come from `kinetext.data.corpus.bandai`.
  kitml      KIT-ML raw (`NNNNN_mmm.xml` + `NNNNN_annotations.json`), FK on the MMM reference model.
  kitml-h3d  HumanML3D-processed KIT-ML (`new_joints/`, `texts/`, `train.txt`/`val.txt`/`test.txt`).
  cmu        CMU motion capture as 3D joints (`mocap_3djoints/SS_TT.npy` + `cmu-trials.csv` [+ `pose_clip.csv`]),
             with KIT-ML's `annotations.json` (--annotations) for the human sentences; the per-trial frame rate
             and the skeleton mapping are kinetext.io.cmu's; labels, sentences and splits kinetext.data.corpus.cmu's.
Several sources (`--source bandai,cmu` with one --input each): each is read and made into its corpus as alone,
its clips get `source`, and one store is written (statistics from the combined training split).
"""

from __future__ import annotations

import functools
import json
import math
import os
import stat
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from tqdm import tqdm

from kinetext.atomic import atomic_write_text
from kinetext.data.splits import assign_splits
from kinetext.data.store import ClipRecord, DatasetStore, check_replaceable
from kinetext.motion.checks import CheckConfig, check_motion
from kinetext.motion.representation import put_on_floor
from kinetext.motion.resample import DEFAULT_FPS, resample
from kinetext.motion.types import Motion, MotionFormatError

SOURCES = ("bandai", "kitml", "kitml-h3d", "cmu")


MIN_FPS, MAX_FPS = 1.0, 240.0  # store rates: the sources are captured at 30-120 fps; the model uses 12.5


@dataclass(frozen=True)
class PrepareConfig:
    source: str
    input: Path
    out: Path
    fps: float = DEFAULT_FPS
    seed: int = 0
    workers: int | None = None  # None: all cores
    mmm_model: Path | None = None  # kitml: the MMM reference model (default: INPUT/mmm.xml)
    checks: CheckConfig = field(default_factory=CheckConfig)
    progress: bool = True
    files_per_task: int = 16
    limit: int | None = None  # only the first N files (sorted), for quick runs
    annotations: Path | None = None  # cmu: KIT-ML annotations.json (human sentences; default INPUT/annotations.json)
    extra_phrasings: int = 0  # bandai, cmu: more training sentences per template clip (`CorpusConfig.extra_phrasings`)

    def __post_init__(self) -> None:
        for src in self.source.split(","):
            if src not in SOURCES:
                raise ValueError(f"unknown source {src!r} (known: {', '.join(SOURCES)})")
        if not (math.isfinite(self.fps) and MIN_FPS <= self.fps <= MAX_FPS):
            raise ValueError(f"fps must be in {MIN_FPS:g}..{MAX_FPS:g}, got {self.fps}")
        if self.limit is not None and self.limit < 1:
            raise ValueError(f"limit must be at least 1 (leave it out for all files), got {self.limit}")
        if not 0 <= self.extra_phrasings <= 100:
            raise ValueError(f"extra_phrasings must be in 0..100, got {self.extra_phrasings}")
        if self.workers is not None and not 1 <= self.workers <= 256:
            raise ValueError(f"workers must be in 1..256 (leave it out for all cores), got {self.workers}")


@dataclass
class LoadedClip:
    """A clip read by a worker: positions at the store fps, on the floor, checked."""

    id: str
    source_file: str
    positions: np.ndarray
    sentences: list[str]
    labels: dict
    split: str | None  # from the source's split files, else None (assigned by seed)
    measurements: dict


@dataclass
class Skipped:
    id: str
    source_file: str
    reason: str
    measurements: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        return {"id": self.id, "source_file": self.source_file, "reason": self.reason, **self.measurements}


@dataclass
class PrepareSummary:
    source: str
    out: str
    fps: float
    clips: int
    frames: int
    source_files: int
    skipped: list[dict]
    seconds_taken: float
    workers: int
    splits: dict[str, int]
    builder: str = ""
    source_clips: int = 0  # clips read and checked, before the corpus (compositions, exclusions)
    source_frames: int = 0
    cpu_seconds: float = 0.0  # CPU time of this process plus that of the workers' loading
    load_average: float = 0.0  # 1-minute load average at the end (other jobs slow the wall time down)

    @property
    def hours(self) -> float:
        return self.frames / self.fps / 3600.0

    def to_dict(self) -> dict:
        d = {k: v for k, v in self.__dict__.items() if k != "skipped"}
        d["hours"] = self.hours
        d["skipped_count"] = len(self.skipped)
        return d

    def format(self) -> str:
        lines = [
            f"kinetext prepare --source {self.source}: {self.source_files} files -> {self.out}",
            f"  clips {self.clips}, frames {self.frames} at {self.fps:g} fps, {self.hours:.2f} h"
            f" ({', '.join(f'{k} {v}' for k, v in self.splits.items())})",
            f"  from {self.source_clips} source clips ({self.source_frames / self.fps / 3600:.2f} h);"
            f" {self.seconds_taken:.1f} s on {self.workers} worker(s) ({self.cpu_seconds:.1f} s CPU,"
            f" load {self.load_average:.1f})" + (f"; corpus: {self.builder}" if self.builder else ""),
            f"  skipped {len(self.skipped)}" + (":" if self.skipped else ""),
        ]
        lines += [f"    {s['id']} ({s['source_file']}): {s['reason']}" for s in self.skipped]
        return "\n".join(lines)


# ---- per-file loaders (run in worker processes) ------------------------------------------------------


def _finish(motion: Motion, cfg: PrepareConfig) -> tuple[np.ndarray, dict, str | None]:
    m = resample(motion, cfg.fps)
    pos = put_on_floor(m.positions)
    res = check_motion(pos, cfg.fps, cfg.checks)
    return pos, res.measurements, (None if res.ok else res.reason)


def _load_bandai(path: str, cfg: PrepareConfig) -> LoadedClip | Skipped:
    from kinetext.data.corpus.bandai import clip_labels
    from kinetext.io.bvh import read_bvh

    p = Path(path)
    try:
        labels = clip_labels(p)
        pos, meas, bad = _finish(read_bvh(p, rig="bandai", fps=cfg.fps), cfg)
    except (MotionFormatError, ValueError) as e:
        return Skipped(p.stem, path, str(e))
    if bad:
        return Skipped(p.stem, path, bad, meas)
    return LoadedClip(p.stem, path, pos, [], labels, None, meas)


def _load_kitml(path: str, cfg: PrepareConfig) -> LoadedClip | Skipped:
    from kinetext.io.mmm import read_annotations, read_meta, read_mmm

    p = Path(path)
    mid = p.name.removesuffix("_mmm.xml")
    try:
        sentences = read_annotations(p.with_name(f"{mid}_annotations.json"))
        meta = read_meta(p.with_name(f"{mid}_meta.json"))
        if not sentences:
            return Skipped(mid, path, "no annotations (empty annotations file)")
        motion = read_mmm(p, _mmm_model(str(cfg.mmm_model or Path(cfg.input) / "mmm.xml")))
        pos, meas, bad = _finish(motion, cfg)
    except (MotionFormatError, ValueError) as e:
        return Skipped(mid, path, str(e))
    if bad:
        return Skipped(mid, path, bad, meas)
    labels = {"height_m": motion.meta["height_m"]}
    for key in ("source", "motion_type"):
        if isinstance(meta.get(key), str):
            labels[key] = meta[key]
    return LoadedClip(mid, path, pos, sentences, labels, None, meas)


@functools.lru_cache(maxsize=2)
def _mmm_model(path: str):
    from kinetext.io.mmm import MMMModel

    return MMMModel.load(path)


def _load_h3d(item: str, cfg: PrepareConfig) -> list[LoadedClip | Skipped]:
    from kinetext.io.humanml3d import h3d_clips

    mid, split = item.split("\t")
    root = Path(cfg.input)
    try:
        clips = h3d_clips(root, mid, split)
    except (MotionFormatError, ValueError) as e:
        return [Skipped(mid, str(root / "new_joints" / f"{mid}.npy"), str(e))]
    out: list[LoadedClip | Skipped] = []
    for c in clips:
        try:
            pos, meas, bad = _finish(c.motion, cfg)
        except ValueError as e:
            out.append(Skipped(c.id, c.source_file, str(e)))
            continue
        if bad:
            out.append(Skipped(c.id, c.source_file, bad, meas))
        else:
            labels = {"segment": list(c.segment)} if c.segment else {}
            out.append(LoadedClip(c.id, c.source_file, pos, c.sentences, labels, c.split, meas))
    return out


@functools.lru_cache(maxsize=2)
def _cmu_tables(root: str, annotations: str | None):
    """(trials, pose classes, KIT-ML sentences per trial, subject rate overrides), once per process."""
    from kinetext.io import cmu

    r = Path(root)
    trials = cmu.read_trials(r / "cmu-trials.csv")
    classes = cmu.read_pose_classes(r / "pose_clip.csv")
    ann = Path(annotations) if annotations else r / "annotations.json"
    kit = cmu.read_kitml_cmu(ann) if (annotations or ann.exists() or ann.is_symlink()) else {}
    frames = {}
    for tid in kit:
        f = r / "mocap_3djoints" / f"{tid}.npy"
        try:  # the header only; a bad file is skipped here and refused, named, when its own trial is read
            frames[tid] = cmu.npy_frames(f)
        except MotionFormatError:
            continue
    return trials, classes, kit, cmu.subject_rates(trials, kit, frames)


def _load_cmu(path: str, cfg: PrepareConfig) -> LoadedClip | Skipped:
    from kinetext.io import cmu

    p = Path(path)
    tid = p.stem
    cid = f"cmu_{tid}"
    try:
        trials, classes, kit, subj = _cmu_tables(str(cfg.input), str(cfg.annotations) if cfg.annotations else None)
        joints = cmu.read_joints(p)
        trial = trials.get(tid)
        sents = kit.get(tid, [])
        subject = int(tid.split("_")[0]) if cmu.TRIAL_RE.match(tid) else -1
        fps, fps_source = cmu.trial_fps(trial, len(joints), sents, subj.get(subject))
        if fps is None:
            return Skipped(cid, path, fps_source)
        if trial is None:
            return Skipped(cid, path, "not listed in cmu-trials.csv (no description)")
        pos = cmu.to_canonical(joints)
        if len(pos) >= 2:
            from kinetext.motion.resample import resample_positions

            pos = cmu.rigid_bones(resample_positions(pos, fps, cfg.fps))
        m = Motion(pos, cfg.fps, cid)
        floored = put_on_floor(m.positions)
        res = check_motion(floored, cfg.fps, cfg.checks)
    except (MotionFormatError, ValueError) as e:
        return Skipped(cid, path, str(e))
    if not res.ok:
        return Skipped(cid, path, res.reason, res.measurements)
    labels = {
        "trial": tid,
        "description": trial.description,
        "style": "normal",
        "content": "",
        "capture_fps": f"{fps * cmu.STORED_EVERY:g}",
        "fps_source": fps_source,
    }
    if tid in classes:
        labels["pose_class"] = classes[tid]
    if sents:
        labels["kitml"] = " | ".join(s.text for s in sents)
        labels["kitml_ids"] = ",".join(sorted({s.kit_id for s in sents}))
    return LoadedClip(cid, path, floored, [], labels, None, res.measurements)


def _run_chunk(fn_name: str, items: list[str], cfg: PrepareConfig) -> tuple[list[LoadedClip | Skipped], float]:
    """Load a chunk of items; returns the results and the CPU seconds this took."""
    cpu0 = time.process_time()
    fn: Callable = {"bandai": _load_bandai, "kitml": _load_kitml, "kitml-h3d": _load_h3d, "cmu": _load_cmu}[fn_name]
    out: list[LoadedClip | Skipped] = []
    for it in items:
        r = fn(it, cfg)
        out.extend(r if isinstance(r, list) else [r])
    return out, time.process_time() - cpu0


# ---- discovery -----------------------------------------------------------------------------------------


def _regular(p: Path) -> bool:
    """A regular file (a symlink counts by its target): a FIFO, a device (/dev/zero) or a folder is not read."""
    try:
        return stat.S_ISREG(p.stat().st_mode)
    except OSError:  # a dangling link, no permission
        return False


def discover(cfg: PrepareConfig) -> list[str]:
    """The work items of a source, sorted: file paths (bandai, kitml) or 'id<TAB>split' (kitml-h3d)."""
    root = Path(cfg.input)
    if not root.is_dir():
        raise FileNotFoundError(f"{root}: input folder not found")
    if cfg.source == "bandai":
        items = sorted(str(p) for p in root.rglob("*.bvh") if (p.parent.parent / "cfg").is_dir() and _regular(p))
        what = "Bandai BVH files (*/data/*.bvh beside a cfg/ folder)"
    elif cfg.source == "kitml":
        items = sorted(str(p) for p in root.rglob("*_mmm.xml") if _regular(p))
        what = "KIT-ML motions (*_mmm.xml)"
        model = Path(cfg.mmm_model or root / "mmm.xml")
        if not model.exists():
            raise FileNotFoundError(f"{model}: MMM reference model not found (pass --mmm-model)")
    elif cfg.source == "cmu":
        if not (root / "cmu-trials.csv").exists():
            raise FileNotFoundError(f"{root}: no cmu-trials.csv (the unpacked cmu-mocap folder is expected)")
        # regular files only (a folder named 01_01.npy, a FIFO are not trials)
        items = sorted(str(p) for p in (root / "mocap_3djoints").glob("*.npy") if _regular(p))
        what = "CMU trials (mocap_3djoints/*.npy)"
        if cfg.annotations is not None and not _regular(Path(cfg.annotations)):
            raise FileNotFoundError(f"{cfg.annotations}: KIT-ML annotations not found (or not a regular file)")
        _cmu_tables(str(root), str(cfg.annotations) if cfg.annotations else None)  # a bad table: one error, here
    else:
        from kinetext.io.humanml3d import read_splits

        if not (root / "new_joints").is_dir():
            raise FileNotFoundError(f"{root}: no new_joints/ folder (a HumanML3D KIT-ML folder is expected)")
        splits = read_splits(root)
        items = [f"{mid}\t{s}" for mid, s in sorted(splits.items())]
        what = "HumanML3D ids in train/val/test.txt"
    if not items:
        raise FileNotFoundError(f"{root}: no {what} found")
    return items[: cfg.limit] if cfg.limit is not None else items


def load_all(cfg: PrepareConfig, items: list[str]) -> tuple[list[LoadedClip], list[Skipped], int]:
    """Read every item in parallel; results in item order. Returns (loaded, skipped, workers)."""
    loaded, skipped, workers, _ = _load_all(cfg, items)
    return loaded, skipped, workers


def _load_all(cfg: PrepareConfig, items: list[str]) -> tuple[list[LoadedClip], list[Skipped], int, float]:
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    workers = max(1, min(cfg.workers or cores, len(items)))
    chunk = max(1, min(cfg.files_per_task, -(-len(items) // (workers * 4))))
    chunks = [items[i : i + chunk] for i in range(0, len(items), chunk)]
    results: list[LoadedClip | Skipped] = []
    worker_cpu = 0.0
    bar = tqdm(total=len(items), desc=f"prepare {cfg.source}", unit="file", disable=not cfg.progress)
    try:
        if workers == 1:
            for c in chunks:
                results.extend(_run_chunk(cfg.source, c, cfg)[0])
                bar.update(len(c))
        else:
            with ProcessPoolExecutor(max_workers=workers) as ex:
                futures = [ex.submit(_run_chunk, cfg.source, c, cfg) for c in chunks]
                for c, f in zip(chunks, futures, strict=True):
                    res, cpu = f.result()
                    results.extend(res)
                    worker_cpu += cpu
                    bar.update(len(c))
    finally:
        bar.close()
    loaded = [r for r in results if isinstance(r, LoadedClip)]
    skipped = [r for r in results if isinstance(r, Skipped)]
    return loaded, skipped, workers, worker_cpu


# ---- corpus (Bandai) -------------------------------------------------------------------------------------


def build_bandai_corpus(clips: list, seed: int, config=None):
    """The boundary to the corpus: kinetext.data.corpus.bandai.build_corpus (sentences, splits, compositions)."""
    from kinetext.data.corpus.bandai import build_corpus
    from kinetext.data.corpus.types import CorpusConfig

    return build_corpus(clips, seed, config or CorpusConfig())


# ---- the pipeline ----------------------------------------------------------------------------------------


def _record(it) -> ClipRecord:
    """A corpus item (`corpus.types.CorpusItem`) as the store's record."""
    return ClipRecord(
        id=it.id,
        source_file=it.source_file,
        sentences=list(it.sentences),
        split=it.split,
        test_sentences=list(it.test_sentences),
        labels=dict(it.labels),
        synthesised=bool(it.synthesised),
        kind=it.kind,
        segments=list(it.segments),
        source_ids=list(it.source_ids),
    )


def _records_for_bandai(loaded: list[LoadedClip], cfg: PrepareConfig):
    from kinetext.data.corpus.types import SourceClip

    clips = [SourceClip(c.id, c.source_file, Motion(c.positions, cfg.fps, c.id), c.labels) for c in loaded]
    from kinetext.data.corpus.types import CorpusConfig

    corpus = build_bandai_corpus(clips, cfg.seed, CorpusConfig(extra_phrasings=cfg.extra_phrasings))
    builder = "kinetext.data.corpus.bandai.build_corpus"
    records = [_record(it) for it in corpus]
    positions = [it.positions for it in corpus]
    excluded = [Skipped(e.id, e.source_file, e.reason, dict(e.measurements)) for e in getattr(corpus, "excluded", [])]
    extra = {
        "builder": builder,
        "seed": cfg.seed,
        "extra_phrasings": cfg.extra_phrasings,
        "split_ids": dict(getattr(corpus, "split_ids", {}) or {}),
        "novel_pairs": dict(getattr(corpus, "novel_pairs", {}) or {}),
    }
    return records, positions, excluded, extra


def _records_for_cmu(loaded: list[LoadedClip], cfg: PrepareConfig):
    from kinetext.data.corpus.cmu import build_corpus
    from kinetext.data.corpus.types import CorpusConfig, SourceClip

    clips = [SourceClip(c.id, c.source_file, Motion(c.positions, cfg.fps, c.id), c.labels) for c in loaded]
    corpus = build_corpus(clips, cfg.seed, CorpusConfig(extra_phrasings=cfg.extra_phrasings))
    records = [_record(it) for it in corpus]
    excluded = [Skipped(e.id, e.source_file, e.reason, dict(e.measurements)) for e in corpus.excluded]
    extra = {"builder": "kinetext.data.corpus.cmu.build_corpus", "seed": cfg.seed, "split_ids": corpus.split_ids,
             "extra_phrasings": cfg.extra_phrasings}  # fmt: skip
    return records, [it.positions for it in corpus], excluded, extra


def _records_plain(loaded: list[LoadedClip], cfg: PrepareConfig):
    missing = [c.id for c in loaded if c.split is None]
    seeded = assign_splits(missing, cfg.seed) if missing else {}
    records = [
        ClipRecord(
            id=c.id,
            source_file=c.source_file,
            sentences=list(c.sentences),
            split=c.split or seeded[c.id],
            labels=dict(c.labels),
            segments=[{"start": 0, "end": len(c.positions), "sentence": s} for s in c.sentences[:1]],
            source_ids=[c.id],
        )
        for c in loaded
    ]
    return records, [c.positions for c in loaded], [], {"seed": cfg.seed}


def _prepare_one(cfg: PrepareConfig):
    items = discover(cfg)
    check_replaceable(Path(cfg.out))  # before minutes of reading, not after
    loaded, skipped, workers, worker_cpu = _load_all(cfg, items)
    if not loaded:
        reasons = "; ".join(f"{s.id}: {s.reason}" for s in skipped[:5])
        raise ValueError(f"{cfg.input}: no clip passed reading and the checks ({len(skipped)} skipped: {reasons})")
    if cfg.source == "bandai":
        records, positions, excluded, extra = _records_for_bandai(loaded, cfg)
    elif cfg.source == "cmu":
        records, positions, excluded, extra = _records_for_cmu(loaded, cfg)
    else:
        records, positions, excluded, extra = _records_plain(loaded, cfg)
    return items, loaded, skipped, workers, worker_cpu, records, positions, excluded, extra


def prepare(cfg: PrepareConfig) -> PrepareSummary:
    """Run the whole pipeline and write the store; returns the summary (also saved in index.json)."""
    if "," in cfg.source:
        raise ValueError(f"prepare: {cfg.source!r} names several sources; call prepare_many with one config each")
    return _prepare(cfg)


def prepare_many(cfgs: list[PrepareConfig]) -> PrepareSummary:
    """Several sources into one store (the first config's out, fps and seed): each source's corpus is built as
    alone (its own splits by source clip), its records get `source`, and the store's statistics come from the
    combined training split. Clip ids must not clash across sources."""
    if not cfgs:
        raise ValueError("prepare: no source given")
    t0 = time.perf_counter()
    cpu0 = time.process_time()
    records: list[ClipRecord] = []
    positions: list[np.ndarray] = []
    skipped_all: list[dict] = []
    extras: dict[str, dict] = {}
    n_items = n_loaded = n_loaded_frames = 0
    workers = 1
    worker_cpu = 0.0
    for c in cfgs:
        if c.fps != cfgs[0].fps:
            raise ValueError(f"prepare: every source must use one fps ({c.source}: {c.fps} != {cfgs[0].fps})")
        items, loaded, skipped, w, wc, recs, pos, excluded, extra = _prepare_one(c)
        for r in recs:
            r.source = c.source
        records += recs
        positions += pos
        skipped_all += [{**s.to_dict(), "source": c.source} for s in skipped + excluded]
        extras[c.source] = {k: v for k, v in extra.items() if k != "seed"}
        n_items += len(items)
        n_loaded += len(loaded)
        n_loaded_frames += int(sum(len(x.positions) for x in loaded))
        workers = max(workers, w)
        worker_cpu += wc
    seen: dict[str, str] = {}
    for r in records:
        if r.id in seen:
            raise ValueError(f"prepare: clip id {r.id!r} comes from both {seen[r.id]} and {r.source}")
        seen[r.id] = r.source
    source = ",".join(c.source for c in cfgs)
    splits: dict[str, int] = {}
    for r in records:
        splits[r.split] = splits.get(r.split, 0) + 1
    out = cfgs[0].out
    summary = PrepareSummary(
        source=source,
        out=str(out),
        fps=cfgs[0].fps,
        clips=len(records),
        frames=int(sum(len(p) for p in positions)),
        source_files=n_items,
        skipped=skipped_all,
        seconds_taken=0.0,
        workers=workers,
        splits=dict(sorted(splits.items())),
        builder="; ".join(str(e.get("builder", "")) for e in extras.values() if e.get("builder")),
        source_clips=n_loaded,
        source_frames=n_loaded_frames,
    )
    extra = {"seed": cfgs[0].seed, "sources": extras, "summary": {}}
    DatasetStore.write(out, records, positions, cfgs[0].fps, source, skipped_all, extra=extra)
    summary.seconds_taken = time.perf_counter() - t0
    summary.cpu_seconds = time.process_time() - cpu0 + worker_cpu
    summary.load_average = os.getloadavg()[0]
    _write_summary(Path(out) / "index.json", summary)
    return summary


def _prepare(cfg: PrepareConfig) -> PrepareSummary:
    t0 = time.perf_counter()
    cpu0 = time.process_time()
    items, loaded, skipped, workers, worker_cpu, records, positions, excluded, extra = _prepare_one(cfg)
    skipped_all = [s.to_dict() for s in skipped + excluded]
    frames = int(sum(len(p) for p in positions))
    splits: dict[str, int] = {}
    for r in records:
        splits[r.split] = splits.get(r.split, 0) + 1
    summary = PrepareSummary(
        source=cfg.source,
        out=str(cfg.out),
        fps=cfg.fps,
        clips=len(records),
        frames=frames,
        source_files=len(items),
        skipped=skipped_all,
        seconds_taken=0.0,
        workers=workers,
        splits=dict(sorted(splits.items())),
        builder=str(extra.get("builder", "")),
        source_clips=len(loaded),
        source_frames=int(sum(len(c.positions) for c in loaded)),
    )
    DatasetStore.write(cfg.out, records, positions, cfg.fps, cfg.source, skipped_all, extra={**extra, "summary": {}})
    summary.seconds_taken = time.perf_counter() - t0
    summary.cpu_seconds = time.process_time() - cpu0 + worker_cpu
    summary.load_average = os.getloadavg()[0]
    _write_summary(Path(cfg.out) / "index.json", summary)
    return summary


def _write_summary(index_file: Path, summary: PrepareSummary) -> None:
    """Put the final summary (with the total time) into index.json, atomically."""
    index = json.loads(index_file.read_text())
    index["summary"] = summary.to_dict()
    atomic_write_text(index_file, json.dumps(index, indent=1))
