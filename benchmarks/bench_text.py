"""Text features with the default encoder (MiniLM, 4 layers -> K = 1,536): sentences per second.

Sentences come from a prepared store's index (--store), else a built-in list; each timed run encodes a fresh
encoder's worth of work (no cache). Reports median / p95 of per-chunk rates after one warm-up chunk.

    python benchmarks/bench_text.py --store /work/stores/bandai --sentences 512 --threads 1
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import load_now, machine, peak_rss_mib, set_threads, summarise, write_result  # noqa: E402


def corpus(store: Path | None, n: int) -> list[str]:
    if store is not None:
        index = json.loads((store / "index.json").read_text(encoding="utf-8"))
        found = list(dict.fromkeys(s for c in index["clips"] for s in c["sentences"] + c.get("test_sentences", [])))
        if found:
            return (found * (n // len(found) + 1))[:n]
    from bench_generate import sentences

    gen = sentences()
    return [next(gen) for _ in range(n)]


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--store", type=Path, default=None)
    p.add_argument("--sentences", type=int, default=512)
    p.add_argument("--chunk", type=int, default=64, help="sentences per encode call (the encoder batches inside)")
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--encoder", default=None, help="default: kinetext.text.encoders.DEFAULT_ENCODER")
    p.add_argument("--out", default=None)
    args = p.parse_args(argv)
    set_threads(args.threads)
    from kinetext.text.encoders import DEFAULT_ENCODER, make_encoder

    spec = args.encoder or DEFAULT_ENCODER
    t = time.perf_counter()
    enc = make_encoder(spec)
    texts = corpus(args.store, args.sentences + args.chunk)
    enc.encode(texts[: args.chunk])  # loads the model; warm-up
    load_s = time.perf_counter() - t
    rates, times = [], []
    for b in range(args.chunk, len(texts), args.chunk):
        chunk = texts[b : b + args.chunk]
        t = time.perf_counter()
        enc.encode(chunk)
        dt = time.perf_counter() - t
        times.append(dt)
        rates.append(len(chunk) / dt)
    total = sum(times)
    res = {
        "benchmark": "text_features",
        "encoder": enc.identity,
        "dim": enc.dim,
        "sentences": args.sentences,
        "mean_words": sum(len(s.split()) for s in texts) / len(texts),
        "load_and_first_chunk_s": load_s,
        "sentences_per_s_overall": args.sentences / total,
        "chunk_seconds": summarise(times),
        "sentences_per_s_median_chunk": sorted(rates)[len(rates) // 2],
        "peak_rss_mib": peak_rss_mib(),
        "load_1m_after": load_now(),
        "machine": machine(),
    }
    write_result("text", res, args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
