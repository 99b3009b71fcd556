"""`kinetext sentence-bank --data STORE [--out FILE]`: the bank of a store's training sentences that generation
snaps each clause onto (kinetext.generation.snap).

    kinetext sentence-bank --data STORE            # into the cache, where every model trained on STORE finds it
    kinetext sentence-bank --data STORE --out FILE # elsewhere (use it with KINETEXT_SENTENCE_BANK=FILE)

Its one-clause sentences of captured clips are encoded once by the sided all-MiniLM-L6-v2 encoder (about 3 minutes
for the 17,900 of the Bandai-Namco + CMU store on 1-2 cores). The file holds the sentences verbatim: it is built where
the data is and not shipped.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--data", required=True, help="dataset store directory (from `kinetext prepare`)")
    p.add_argument("--out", type=Path, default=None, help="the bank file (default: the cache path of this store's "
                   "training vocabulary, where generation looks)")  # fmt: skip
    p.add_argument("--threads", type=int, default=None, help="torch CPU threads")
    p.add_argument("--overwrite", action="store_true", help="replace an existing bank file")


def run(args: argparse.Namespace) -> int:
    import torch

    from kinetext.atomic import refuse_existing
    from kinetext.data.store import DatasetStore, store_identity, training_vocabulary
    from kinetext.generation.snap import bank_path, build_bank, save_bank
    from kinetext.models.masked import SidedSentenceEncoder

    if args.threads is not None:
        if not 1 <= args.threads <= 1024:
            raise ValueError(f"--threads must be in 1..1024, got {args.threads}")
        torch.set_num_threads(args.threads)
    store = DatasetStore.open(args.data)
    out = args.out if args.out is not None else bank_path(training_vocabulary(store))
    if not args.overwrite:
        refuse_existing([out])
    started = time.monotonic()
    bank = build_bank(store, SidedSentenceEncoder())
    save_bank(out, bank, store_identity(store))
    print(
        f"encoded {len(bank.texts)} training sentences of {store.path} in {time.monotonic() - started:.0f} s; "
        f"wrote {out}"
    )
    return 0
