"""Training-batch building on a real store, as the trainer does it between steps: milliseconds per batch of 32
(memory-mapped features, random crop, padding, cached word features), against the step it precedes.

    python benchmarks/bench_loader.py --store stores/bandai --preset cpu --epochs 2
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import load_now, machine, peak_rss_mib, set_threads, summarise, write_result  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--store", type=Path, required=True)
    p.add_argument("--preset", default="cpu", choices=("cpu", "paper"))
    p.add_argument("--epochs", type=int, default=2)
    p.add_argument("--text-cache", default=None, help="default: the default text-feature cache")
    p.add_argument("--out", default=None)
    args = p.parse_args(argv)
    set_threads(1)

    from kinetext.config import make_config
    from kinetext.data.batches import BatchSampler, PairDataset
    from kinetext.data.store import DatasetStore
    from kinetext.text.cache import text_features

    cfg = make_config(args.preset, None)
    store = DatasetStore.open(args.store)
    words, _ = text_features(cfg.data.text_encoder, args.text_cache)
    t = time.perf_counter()
    # fills the cache once: the train and val sentences, as `kinetext train` does before its first step
    sentences = sorted({s for split in ("train", "val") for i in store.split(split) for s in store.clips[i].sentences})
    if sentences:
        words(sentences)
    fill = time.perf_counter() - t
    ds = PairDataset(store, "train", words, cfg.data, cfg.seed)
    bs = cfg.optim.batch_size
    sampler = BatchSampler(ds.lengths(), bs, cfg.seed, True, cfg.data.bucket_batches, 0, 1, drop_last=True)
    epochs = []
    for epoch in range(args.epochs):
        times, frames = [], []
        for idx in sampler.epoch_batches(epoch):
            t = time.perf_counter()
            batch = ds.batch(idx, epoch)
            times.append(time.perf_counter() - t)
            frames.append(int(batch.features.shape[1]))
        epochs.append({"epoch": epoch, "batches": len(times), "total_s": sum(times), "max_frames": max(frames),
                       **summarise(times), "load_1m": load_now()})  # fmt: skip
    write_result(
        "loader",
        {"benchmark": "loader", "store": str(args.store), "preset": args.preset, "batch": bs,
         "text_cache_fill_s": fill, "epochs": epochs, "peak_rss_mib": peak_rss_mib(), "machine": machine()},
        args.out,
    )  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
