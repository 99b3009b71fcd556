"""`kinetext generate`: sentence(s) -> animation files (.npy .json .bvh .mp4 .gif .html .png, by extension).

  kinetext generate "TEXT" [--checkpoint PATH] [--seconds S | --frames N] [--seed N] -o OUT [-o OUT2 ...]
  kinetext generate --from-file sentences.txt -o OUT_DIR [--format npy,bvh,...] [--batch-size B]
Batch mode writes OUT_DIR/NNNN_<words>.<ext> per sentence and format as it goes (CHUNK_SENTENCES at a time, a
line per sentence in OUT_DIR/.manifest.partial.jsonl), then OUT_DIR/manifest.json. A rerun of the same batch
continues after the last whole chunk; another batch, or files this batch did not write, are refused without
--overwrite.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import re
import sys
from pathlib import Path

from kinetext.atomic import atomic_write_text, folder_lock, no_replace, remove_stale_temps
from kinetext.console import add_trust_argument, one_line_warnings
from kinetext.render.export import (
    FORMATS,
    ExportOptions,
    add_export_arguments,
    check_output_path,
    export_job_fields,
    export_settings,
    prepared_frames,
    write_outputs,
)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("text", nargs="?", help="the sentence (omit with --from-file)")
    p.add_argument("--from-file", type=Path, help="one sentence per line (blank lines and '#' lines are skipped)")
    p.add_argument(
        "-o", "--output", action="append", default=[], help="output file (repeatable); a folder with --from-file"
    )
    p.add_argument("--format", default="npy", help=f"batch mode: comma list of {','.join(FORMATS)} (default npy)")
    p.add_argument("--checkpoint", help="a .safetensors checkpoint (default: the bundled one)")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--seconds", type=float, help="total length in seconds (default: predicted from the sentence)")
    g.add_argument("--frames", type=int, help="total length in frames at the checkpoint's fps")
    p.add_argument(
        "--seed", type=int, default=0, help="recorded in the outputs; no effect on these (deterministic) models"
    )
    p.add_argument("--no-split", action="store_true", help="generate the whole sentence at once (no clause splitting)")
    p.add_argument(
        "--literal",
        action="store_true",
        help="read every word as written (default: verbs the model never saw are read as their WordNet relatives)",
    )
    p.add_argument("--batch-size", type=int, default=32)
    p.add_argument(
        "--no-fit", action="store_true", help="write the positions as the model predicts them (no rigid body, no feet)"
    )
    p.add_argument("--no-feet", action="store_true", help="fit the rigid body but do not plant the feet")
    p.add_argument("--device", default="cpu")
    p.add_argument("--threads", type=int, default=1, help="torch CPU threads (default 1: fastest for generation)")
    p.add_argument("--dpi", type=int, default=100, help="resolution of .mp4/.gif renders (10..600)")
    add_export_arguments(p, "the checkpoint's, 12.5 for the bundled model")
    p.add_argument("--overwrite", action="store_true", help="replace existing output files")
    add_trust_argument(p)
    p.add_argument("--quiet", action="store_true", help="no progress bar")  # fmt: skip


def _slug(sentence: str, n: int = 48) -> str:
    s = re.sub(r"[^a-z0-9]+", "-", sentence.lower()).strip("-")
    return s[:n].rstrip("-") or "sentence"


MAX_SENTENCE_FILE_BYTES = 64 * 1024 * 1024  # 64 MiB: a million ordinary sentences
CHUNK_SENTENCES = 256  # batch mode generates and writes this many sentences at a time: memory stays bounded
MANIFEST = "manifest.json"
JOURNAL = ".manifest.partial.jsonl"  # batch progress: one line per finished sentence, appended as files are written
MAX_DPI = 600
MAX_MANIFEST_BYTES = 1 << 30  # a 100,000-sentence batch's manifest is ~20 MB
MAX_JOURNAL_BYTES = 1 << 30
MAX_JOURNAL_LINE = 1 << 20  # one sentence's line is under 2 kB


def read_sentences(path: Path) -> list[str]:
    """The sentences of a --from-file file (blank and `#` lines skipped), each checked by `validate_sentence`;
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


def run(args: argparse.Namespace) -> int:
    with one_line_warnings("generate"):
        return _run(args)


def _check_options(args: argparse.Namespace) -> None:
    if not 10 <= args.dpi <= MAX_DPI:
        raise ValueError(f"--dpi must be in 10..{MAX_DPI}, got {args.dpi}")
    if not 0 <= args.seed < 2**63:
        raise ValueError(f"--seed must be a whole number in 0..2**63-1, got {args.seed}")
    if not 1 <= args.batch_size <= 4096:
        raise ValueError(f"--batch-size must be in 1..4096, got {args.batch_size}")
    if not 1 <= args.threads <= 1024:
        raise ValueError(f"--threads must be in 1..1024, got {args.threads}")
    from kinetext.training.train_cmd import check_device

    check_device(args.device)
    export_settings(args)  # --fps, --rig, --trim: refused before anything is loaded


def _run(args: argparse.Namespace) -> int:
    from kinetext.generation.generate import Generator
    from kinetext.motion.fit import FitConfig
    from kinetext.render.stick import StickConfig

    if args.from_file is None and not args.text:
        raise ValueError("give a sentence, or --from-file FILE")
    if args.from_file is not None and args.text:
        raise ValueError("give a sentence or --from-file, not both")
    if not args.output:
        raise ValueError("give at least one output with -o (e.g. -o walk.mp4)")
    _check_options(args)
    stick = StickConfig(dpi=args.dpi)
    fit = None if args.no_fit else FitConfig(feet=not args.no_feet)
    if args.from_file is None:
        outputs = [check_output_path(o) for o in args.output]  # refuse unknown formats before loading anything
        if not args.overwrite:
            _refuse_existing(outputs)
        gen = Generator.load(
            args.checkpoint, device=args.device, threads=args.threads, fit=fit, trust=args.trust_checkpoint,
            lexicon=not args.literal,
        )  # fmt: skip
        result = gen.generate(
            args.text, seconds=args.seconds, frames=args.frames, seed=args.seed, split=not args.no_split
        )
        if result.rewrites:
            print(f"read {result.rewrites_text()} (words the model never saw; --literal to keep them)")
        opts = ExportOptions(
            sentence=args.text, model_id=gen.model_id, stick=stick, extra=_extra(result), **export_settings(args)
        )
        for folder in {o.parent for o in outputs}:  # what a killed run left: temps its owner records say are stale
            remove_stale_temps(folder, [o.name for o in outputs if o.parent == folder])
        with no_replace(not args.overwrite):  # the binding check: at the rename (a file made meanwhile is kept)
            written = write_outputs(outputs, result.positions, result.fps, opts)
        frames, fps = prepared_frames(result.positions, result.fps, opts), opts.fps or result.fps  # as written
        for path in written:
            print(f"{path}  ({frames} frames, {frames / fps:.2f} s at {fps:g} fps)")
        return 0
    return _run_batch(args, stick, fit)


def _refuse_existing(paths: list[Path], what: str = "") -> None:
    from kinetext.atomic import describe_existing

    there = [p for p in paths if p.exists() or p.is_symlink()]
    if there:
        more = f" and {len(there) - 1} more" if len(there) > 1 else ""
        raise FileExistsError(
            f"{there[0]}: exists ({describe_existing(there[0])}){more}{what}; pass --overwrite to replace, "
            "or choose another output"
        )


def _job(args: argparse.Namespace, sentences: list[str], formats: list[str], gen) -> dict:
    """What makes a batch's files: a rerun with the same job continues it, another job is refused."""
    import hashlib

    digest = hashlib.sha256("\n".join(sentences).encode()).hexdigest()
    weights = gen.ckpt.metadata.get("weights_sha256") or gen.model_id
    return {
        "sentences_sha256": digest,
        "count": len(sentences),
        "weights": weights,
        "seed": args.seed,
        "split": not args.no_split,
        "seconds": args.seconds,
        "frames": args.frames,
        "formats": formats,
        "batch_size": args.batch_size,
        "dpi": args.dpi,
        **({"literal": True} if args.literal else {}),  # only when set: a job written before --literal still matches
        **export_job_fields(args),  # likewise --fps, --rig, --trim, --loop
    }


def _read_journal(path: Path) -> tuple[dict | None, list[dict], set[int]]:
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


def _run_batch(args: argparse.Namespace, stick, fit) -> int:
    from kinetext.generation.generate import Generator

    if len(args.output) != 1:
        raise ValueError("with --from-file, give one output folder: -o OUT_DIR")
    out_dir = Path(args.output[0])
    if out_dir.exists() and not out_dir.is_dir():
        raise ValueError(f"{out_dir}: is a file; with --from-file -o names a folder")
    formats = [f.strip().lower().lstrip(".") for f in args.format.split(",") if f.strip()]
    if not formats:
        raise ValueError("--format names no format")
    for f in formats:
        check_output_path(out_dir / f"x.{f}")
    source = args.from_file.resolve()
    if source.parent == out_dir.resolve() and (source.name in (MANIFEST, JOURNAL) or re.match(r"\d{4,}_", source.name)):
        raise ValueError(f"{args.from_file}: is inside -o {out_dir} and would be overwritten; choose another -o")
    sentences = read_sentences(args.from_file)
    gen = Generator.load(
        args.checkpoint, device=args.device, threads=args.threads, fit=fit, trust=args.trust_checkpoint,
        lexicon=not args.literal,
    )  # fmt: skip
    job = _job(args, sentences, formats, gen)
    made = not out_dir.exists()
    out_dir.mkdir(parents=True, exist_ok=True)
    try:
        with folder_lock(out_dir, "this batch folder"):  # a second batch here refuses instead of interleaving
            return _run_locked_batch(args, stick, gen, out_dir, formats, sentences, job)
    finally:
        if made:  # refused before writing anything: leave no empty folder behind
            with contextlib.suppress(OSError):
                out_dir.rmdir()


def _run_locked_batch(args, stick, gen, out_dir: Path, formats: list[str], sentences: list[str], job: dict) -> int:
    manifest, journal = out_dir / MANIFEST, out_dir / JOURNAL
    done: list[dict] = []
    started: set[int] = set()
    if manifest.exists() and not args.overwrite:
        from kinetext.io.textfile import read_utf8

        try:  # bounded, regular files only: a FIFO would hang, a link to /dev/zero read without end
            old = json.loads(read_utf8(manifest, "batch manifest", MAX_MANIFEST_BYTES))
        except (OSError, ValueError, RecursionError):
            old = None
        if isinstance(old, dict) and old.get("job") == job:
            print(f"{out_dir}: already complete ({len(sentences)} sentences; {manifest})", file=sys.stderr)
            return 0
        raise FileExistsError(
            f"{manifest}: exists (from another batch or not a kinetext manifest); pass --overwrite to replace that "
            "batch's files, or choose another -o"
        )
    if journal.exists() and not args.overwrite:
        old_job, done, started = _read_journal(journal)
        if old_job != job:
            raise FileExistsError(
                f"{journal}: an unfinished batch with other sentences or options is in {out_dir}; rerun it as it was "
                "to continue, pass --overwrite to start this one there, or choose another -o"
            )
    stems = [f"{i:04d}_{_slug(s)}" for i, s in enumerate(sentences)]
    chunk = max(CHUNK_SENTENCES // args.batch_size, 1) * args.batch_size
    first = (len(done) // chunk) * chunk  # only whole chunks are kept: a rerun makes the same motions
    done = done[:first]
    ours: set[str] = set()
    if not args.overwrite:
        # ours: the files of a chunk an earlier run of this batch started (its journal says so)
        ours = {f"{stems[i]}.{f}" for c in started for i in range(c, min(c + chunk, len(sentences))) for f in formats}
        ours |= {name for item in done for name in item["files"]}
        planned = [out_dir / f"{stems[i]}.{f}" for i in range(first, len(sentences)) for f in formats]
        _refuse_existing([p for p in planned if p.name not in ours], f" in -o {out_dir}, not written by this batch")
    remove_stale_temps(out_dir)  # temps a killed run of this batch left (by their owner records)
    if first == 0:
        atomic_write_text(journal, json.dumps({"job": job}) + "\n")
    else:  # drop the lines of a chunk cut short; it is made again
        rows = [{"job": job}] + [r for c in range(0, first, chunk) for r in ({"chunk": c}, *done[c : c + chunk])]
        atomic_write_text(journal, "".join(json.dumps(r) + "\n" for r in rows))
    if first:
        print(f"{out_dir}: continuing after {first} of {len(sentences)} sentences", file=sys.stderr)
    bar = None
    if not args.quiet:
        from tqdm import tqdm

        bar = tqdm(total=len(sentences), initial=first, unit="sentence", desc="generate")
    try:
        for c in range(first, len(sentences), chunk):
            results = gen.generate_batch(
                sentences[c : c + chunk], seconds=args.seconds, frames=args.frames, seed=args.seed,
                split=not args.no_split, batch_size=args.batch_size,
            )  # fmt: skip
            _append(journal, [json.dumps({"chunk": c})])  # before its files: a rerun knows they are this batch's
            lines = []
            for i, r in enumerate(results, start=c):
                opts = ExportOptions(
                    sentence=r.sentence, model_id=gen.model_id, stick=stick, extra=_extra(r), **export_settings(args)
                )
                targets = [out_dir / f"{stems[i]}.{f}" for f in formats]
                with no_replace(not args.overwrite and not any(t.name in ours for t in targets)):
                    paths = write_outputs(targets, r.positions, r.fps, opts)
                frames = prepared_frames(r.positions, r.fps, opts)  # as written (--fps, --trim, --loop)
                lines.append(json.dumps({"sentence": r.sentence, "frames": frames, "files": [p.name for p in paths]}))
            del results
            _append(journal, lines)
            if bar is not None:
                bar.update(len(lines))
    finally:
        if bar is not None:
            bar.close()
    _write_manifest(manifest, journal, job, gen, args)
    journal.unlink()
    print(f"{out_dir}: {len(sentences)} sentences x {len(formats)} formats", file=sys.stderr)
    return 0


def _append(journal: Path, lines: list[str]) -> None:
    import os

    try:
        with open(journal, "a", encoding="utf-8") as fh:
            fh.write("".join(ln + "\n" for ln in lines))
            fh.flush()
            os.fsync(fh.fileno())
    except OSError as e:
        raise OSError(e.errno, f"cannot write {journal}: {e.strerror}") from None


def _write_manifest(manifest: Path, journal: Path, job: dict, gen, args: argparse.Namespace) -> None:
    """manifest.json from the journal, atomically, item by item (nothing of the batch is held in memory)."""
    from kinetext.atomic import atomic_path

    fps = args.fps or gen.fps  # the files' rate
    head = {"model_id": gen.model_id, "fps": fps, "seed": args.seed, "split": not args.no_split, "job": job}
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


def _extra(result) -> dict:
    extra = {"seed": result.seed, "segments": result.segments}
    if result.rewrites:
        extra["rewrites"] = [list(r) for r in result.rewrites]
    return extra
