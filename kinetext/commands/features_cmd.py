"""`kinetext features`: featurise every sentence of a dataset store into the word-feature cache."""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

from kinetext.text.encoders import DEFAULT_ENCODER
from kinetext.text.words import validate_sentence


def store_sentences(store: str | Path) -> list[str]:
    """All distinct sentences of a store (clips' sentences, test_sentences and segment sentences), in store order."""
    index_file = Path(store) / "index.json"
    if not index_file.is_file():
        raise ValueError(f"not a dataset store (no index.json): {store}")
    try:
        clips = json.loads(index_file.read_text())["clips"]
    except (json.JSONDecodeError, KeyError, TypeError) as e:
        raise ValueError(f"{index_file}: unreadable store index ({e})") from None
    out: dict[str, None] = {}
    for i, clip in enumerate(clips):
        where = f"{index_file}: clips[{i}] ({str(clip.get('id', '?'))[:80]})" if isinstance(clip, dict) else ""
        if not where:
            raise ValueError(f"{index_file}: clips[{i}] must be an object")
        for key in ("sentences", "test_sentences"):
            vals = clip.get(key) or []
            if not isinstance(vals, list) or not all(isinstance(s, str) for s in vals):
                raise ValueError(f"{where}.{key} must be a list of strings")
            for k, s in enumerate(vals):
                _check(s, f"{where}.{key}[{k}]")
            out.update(dict.fromkeys(vals))
        for seg in clip.get("segments") or []:
            if isinstance(seg, dict) and isinstance(seg.get("sentence"), str):
                _check(seg["sentence"], f"{where}.segments")
                out[seg["sentence"]] = None
    return list(out)


def _check(sentence: str, where: str) -> None:
    """The encoders' own rule (`validate_sentence`), with the store, clip and field named."""
    try:
        validate_sentence(sentence)
    except ValueError as e:
        raise ValueError(f"{where}: {e}") from None


def default_threads() -> int:
    """All cores on an idle machine; 1 when the machine is already busy: on a loaded 2-core box torch with 2 threads
    ran slower than with 1 (threads wait on each other; `benchmarks/bench_text.py --threads N`,
    docs/text-features.md)."""
    cores = os.cpu_count() or 1
    try:
        busy = os.getloadavg()[0] >= cores - 0.5
    except OSError:
        busy = False
    return 1 if busy else cores


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--store", required=True, type=Path, help="dataset store directory (with index.json)")
    parser.add_argument(
        "--encoder", default=DEFAULT_ENCODER, help="minilm[:LAYERS][:first|mean], bert:DIR:LAYERS[:POOLING] or glove"
    )
    parser.add_argument(
        "--cache",
        type=Path,
        default=None,
        help="cache root (default: $KINETEXT_TEXT_CACHE or ~/.cache/kinetext/text-features)",
    )
    parser.add_argument("--dtype", default="float32", choices=("float32", "float16"))
    parser.add_argument("--batch-size", type=int, default=64)
    parser.add_argument(
        "--threads", type=int, default=None, help="torch CPU threads (default: all cores, 1 if the machine is busy)"
    )


def run(args: argparse.Namespace) -> int:
    import torch

    from kinetext.text.cache import FeatureCache, default_cache_dir
    from kinetext.text.encoders import make_encoder

    threads = args.threads if args.threads is not None else default_threads()
    torch.set_num_threads(max(1, threads))
    sentences = store_sentences(args.store)
    encoder = make_encoder(args.encoder, batch_size=args.batch_size)
    cache = FeatureCache(args.cache or default_cache_dir(), encoder, dtype=args.dtype)
    todo = sum(1 for s in sentences if s not in cache)
    print(
        f"{len(sentences)} sentences, {todo} to compute, encoder {encoder.identity} (K={encoder.dim}), "
        f"{threads} threads"
    )
    done = 0
    t0 = time.perf_counter()

    def progress(n: int) -> None:
        nonlocal done
        done += n
        rate = done / max(time.perf_counter() - t0, 1e-9)
        print(f"  {done}/{todo} ({rate:.1f} sentences/s)", file=sys.stderr)

    cache.get(sentences, progress=progress)
    dt = time.perf_counter() - t0
    rate = f", {todo / dt:.1f} sentences/s" if todo else ""
    print(f"cache {cache.dir}: {len(cache)} sentences; computed {todo} in {dt:.1f} s{rate}")
    return 0
