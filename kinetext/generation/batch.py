"""A resumable batch: many sentences -> files in one folder, written as they are made, continued after a kill.

    spec = BatchSpec(read_sentences(path), ["npy", "bvh"], frames=50)
    run_batch(generator, spec, out_dir, write)   # write(result, targets) -> (paths written, frames as written)

The files of sentence i are OUT_DIR/NNNN_<words>.<ext> (NNNN = i, 4 digits or more). Sentences are generated and
written CHUNK_SENTENCES at a time (memory stays bounded); OUT_DIR/.manifest.partial.jsonl (JOURNAL) records the job,
then each chunk before its files and a line per sentence after them; at the end OUT_DIR/manifest.json (MANIFEST) is
written from it and the journal removed. A rerun of the same job continues after the last whole chunk (its motions
are the same); another job, or files this job did not write, are refused unless `overwrite`. The folder is locked
while a batch writes in it. How a result becomes files is the caller's `write` (`kinetext generate` passes
`render.export.write_outputs`), so this module knows the folder, not the formats.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import re
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

from kinetext.atomic import atomic_path, atomic_write_text, folder_lock, no_replace, remove_stale_temps
from kinetext.console import refuse_existing

if TYPE_CHECKING:
    from kinetext.generation.generate import Generation, Generator

MAX_SENTENCE_FILE_BYTES = 64 * 1024 * 1024  # 64 MiB: a million ordinary sentences
CHUNK_SENTENCES = 256  # generated and written this many sentences at a time: memory stays bounded
MANIFEST = "manifest.json"
JOURNAL = ".manifest.partial.jsonl"  # batch progress: one line per finished sentence, appended as files are written
MAX_MANIFEST_BYTES = 1 << 30  # a 100,000-sentence batch's manifest is ~20 MB
MAX_JOURNAL_BYTES = 1 << 30
MAX_JOURNAL_LINE = 1 << 20  # one sentence's line is under 2 kB

# (one sentence's Generation, its target paths) -> (the paths written, the frames as written)
WriteFiles = Callable[["Generation", list[Path]], tuple[list[Path], int]]


@dataclass(frozen=True)
class BatchSpec:
    """What makes a batch's files. `options`: the caller's further settings that change the files (e.g. the
    command's dpi and export settings), recorded in the job after the generation settings; `fps`: the files'
    frame rate for the manifest (None: the generator's)."""

    sentences: Sequence[str]
    formats: Sequence[str]
    seconds: float | None = None
    frames: int | None = None
    seed: int = 0
    split: bool = True
    batch_size: int = 32
    options: dict = field(default_factory=dict)
    fps: float | None = None


def read_sentences(path: Path) -> list[str]:
    """The sentences of a sentence file (blank and `#` lines skipped), each checked by `validate_sentence`;
    a refusal names the file and the line."""
    from kinetext.io.textfile import read_utf8
    from kinetext.text.words import SentenceError, validate_sentence

    text = read_utf8(path, "sentence file", MAX_SENTENCE_FILE_BYTES)
    out = []
    # lines end at \n (or \r\n) only: str.splitlines would also split at U+2028, \x0c, \x85, \x1c... inside a sentence
    for number, line in enumerate(text.removesuffix("\n").split("\n"), start=1):
        line = line.removesuffix("\r")
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        try:
            validate_sentence(line.strip())
        except SentenceError as e:
            raise ValueError(f"{path}: line {number}: {e}") from None
        out.append(line.strip())
    if not out:
        raise ValueError(f"{path}: no sentences (one per line)")
    return out


def check_source(source: Path, out_dir: Path) -> None:
    """Refuse a sentence file that a batch into `out_dir` would overwrite (its manifest, journal or an output)."""
    resolved = source.resolve()
    if resolved.parent == out_dir.resolve() and (
        resolved.name in (MANIFEST, JOURNAL) or re.match(r"\d{4,}_", resolved.name)
    ):
        raise ValueError(f"{source}: is inside -o {out_dir} and would be overwritten; choose another -o")


def slug(sentence: str, n: int = 48) -> str:
    """The <words> part of a sentence's file names."""
    s = re.sub(r"[^a-z0-9]+", "-", sentence.lower()).strip("-")
    return s[:n].rstrip("-") or "sentence"


def job_record(spec: BatchSpec, generator: Generator) -> dict:
    """The job a journal and a manifest record: a rerun with the same job continues it, another job is refused."""
    digest = hashlib.sha256("\n".join(spec.sentences).encode()).hexdigest()
    weights = generator.ckpt.metadata.get("weights_sha256") or generator.model_id
    return {
        "sentences_sha256": digest,
        "count": len(spec.sentences),
        "weights": weights,
        "seed": spec.seed,
        "split": spec.split,
        "seconds": spec.seconds,
        "frames": spec.frames,
        "formats": list(spec.formats),
        "batch_size": spec.batch_size,
        **spec.options,
    }


def read_journal(path: Path) -> tuple[dict | None, list[dict], set[int]]:
    """(job, finished items, started chunks) of a batch journal; a last line cut short by a kill is ignored."""
    from kinetext.io.textfile import require_regular

    require_regular(path, "batch journal", MAX_JOURNAL_BYTES)  # a FIFO hangs, /dev/zero has no line end
    job, items, started = None, [], set()
    with open(path, encoding="utf-8", errors="replace") as fh:
        for k, line in enumerate(iter(lambda: fh.readline(MAX_JOURNAL_LINE), "")):
            try:
                row = json.loads(line)
            except ValueError:
                break
            if not isinstance(row, dict):
                break
            if k == 0:
                job = row.get("job")
            elif isinstance(row.get("chunk"), int):
                started.add(row["chunk"])
            elif isinstance(row.get("files"), list):
                items.append(row)
    return job, items, started


def run_batch(
    generator: Generator,
    spec: BatchSpec,
    out_dir: Path,
    write: WriteFiles,
    overwrite: bool = False,
    progress: bool = True,
) -> int:
    """Generate `spec` into `out_dir` (made if missing, locked while writing), continuing a killed run of the same
    job; returns 0. Progress lines go to stderr, a bar too with `progress`."""
    job = job_record(spec, generator)
    made = not out_dir.exists()
    out_dir.mkdir(parents=True, exist_ok=True)
    try:
        with folder_lock(out_dir, "this batch folder"):  # a second batch here refuses instead of interleaving
            return _run_locked(generator, spec, out_dir, write, overwrite, progress, job)
    finally:
        if made:  # refused before writing anything: leave no empty folder behind
            with contextlib.suppress(OSError):
                out_dir.rmdir()


def _run_locked(
    generator: Generator, spec: BatchSpec, out_dir: Path, write: WriteFiles, overwrite: bool, progress: bool, job: dict
) -> int:
    sentences, formats = list(spec.sentences), list(spec.formats)
    manifest, journal = out_dir / MANIFEST, out_dir / JOURNAL
    done: list[dict] = []
    started: set[int] = set()
    if manifest.exists() and not overwrite:
        from kinetext.io.textfile import read_utf8

        try:  # bounded, regular files only: a FIFO would hang, a link to /dev/zero read without end
            old = json.loads(read_utf8(manifest, "batch manifest", MAX_MANIFEST_BYTES))
        except (OSError, ValueError, RecursionError):
            old = None
        if isinstance(old, dict) and old.get("job") == job:
            listed = [f for item in old.get("items") or [] if isinstance(item, dict) for f in item.get("files") or []]
            missing = [f for f in listed if isinstance(f, str) and not (out_dir / f).is_file()]
            if missing:
                raise FileNotFoundError(
                    f"{out_dir}: this batch is complete by its manifest, but {len(missing)} of its files are gone "
                    f"(first: {missing[0]}); pass --overwrite to make the batch again"
                )
            print(f"{out_dir}: already complete ({len(sentences)} sentences; {manifest})", file=sys.stderr)
            return 0
        raise FileExistsError(
            f"{manifest}: exists (from another batch or not a kinetext manifest); pass --overwrite to replace that "
            "batch's files, or choose another -o"
        )
    if journal.exists() and not overwrite:
        old_job, done, started = read_journal(journal)
        if old_job != job:
            raise FileExistsError(
                f"{journal}: an unfinished batch with other sentences or options is in {out_dir}; rerun it as it was "
                "to continue, pass --overwrite to start this one there, or choose another -o"
            )
    stems = [f"{i:04d}_{slug(s)}" for i, s in enumerate(sentences)]
    chunk = max(CHUNK_SENTENCES // spec.batch_size, 1) * spec.batch_size
    first = (len(done) // chunk) * chunk  # only whole chunks are kept: a rerun makes the same motions
    done = done[:first]
    ours: set[str] = set()
    if not overwrite:
        # ours: the files of a chunk an earlier run of this batch started (its journal says so)
        ours = {f"{stems[i]}.{f}" for c in started for i in range(c, min(c + chunk, len(sentences))) for f in formats}
        ours |= {name for item in done for name in item["files"]}
        planned = [out_dir / f"{stems[i]}.{f}" for i in range(first, len(sentences)) for f in formats]
        refuse_existing([p for p in planned if p.name not in ours], f" in -o {out_dir}, not written by this batch")
    remove_stale_temps(out_dir)  # temps a killed run of this batch left (by their owner records)
    if first == 0:
        atomic_write_text(journal, json.dumps({"job": job}) + "\n")
    else:  # drop the lines of a chunk cut short; it is made again
        rows = [{"job": job}] + [r for c in range(0, first, chunk) for r in ({"chunk": c}, *done[c : c + chunk])]
        atomic_write_text(journal, "".join(json.dumps(r) + "\n" for r in rows))
    if first:
        print(f"{out_dir}: continuing after {first} of {len(sentences)} sentences", file=sys.stderr)
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(sentences), initial=first, unit="sentence", desc="generate")
    try:
        for c in range(first, len(sentences), chunk):
            results = generator.generate_batch(
                sentences[c : c + chunk], seconds=spec.seconds, frames=spec.frames, seed=spec.seed,
                split=spec.split, batch_size=spec.batch_size,
            )  # fmt: skip
            _append(journal, [json.dumps({"chunk": c})])  # before its files: a rerun knows they are this batch's
            lines = []
            for i, r in enumerate(results, start=c):
                targets = [out_dir / f"{stems[i]}.{f}" for f in formats]
                with no_replace(not overwrite and not any(t.name in ours for t in targets)):
                    paths, frames = write(r, targets)
                lines.append(json.dumps({"sentence": r.sentence, "frames": frames, "files": [p.name for p in paths]}))
            del results
            _append(journal, lines)
            if bar is not None:
                bar.update(len(lines))
    finally:
        if bar is not None:
            bar.close()
    _write_manifest(manifest, journal, job, generator, spec)
    journal.unlink()
    print(f"{out_dir}: {len(sentences)} sentences x {len(formats)} formats", file=sys.stderr)
    return 0


def _append(journal: Path, lines: list[str]) -> None:
    try:
        with open(journal, "a", encoding="utf-8") as fh:
            fh.write("".join(ln + "\n" for ln in lines))
            fh.flush()
            os.fsync(fh.fileno())
    except OSError as e:
        raise OSError(e.errno, f"cannot write {journal}: {e.strerror}") from None


def _write_manifest(manifest: Path, journal: Path, job: dict, generator: Generator, spec: BatchSpec) -> None:
    """manifest.json from the journal, atomically, item by item (nothing of the batch is held in memory)."""
    fps = spec.fps or generator.fps  # the files' rate
    head = {"model_id": generator.model_id, "fps": fps, "seed": spec.seed, "split": spec.split, "job": job}
    with atomic_path(manifest, suffix=".tmp") as tmp, open(tmp, "w", encoding="utf-8") as out:
        out.write(json.dumps(head, indent=1)[:-2] + ',\n "items": [')
        with open(journal, encoding="utf-8") as fh:
            next(fh)
            k = 0
            for line in fh:
                if line.startswith('{"chunk"'):
                    continue
                out.write(("," if k else "") + "\n  " + line.strip())
                k += 1
        out.write("\n ]\n}\n")
