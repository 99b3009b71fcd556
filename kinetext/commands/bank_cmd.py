"""`kinetext sentence-bank --data STORE [--out FILE]`: the bank of a store's training sentences that generation
snaps each clause onto (kinetext.generation.snap).

    kinetext sentence-bank --data STORE                    # for the bundled model, into the cache where it looks
    kinetext sentence-bank --data STORE --checkpoint FILE  # for another model trained on STORE
    kinetext sentence-bank --data STORE --out FILE         # elsewhere (use it with KINETEXT_SENTENCE_BANK=FILE)

The bank is keyed by the model's training vocabulary; STORE must be the store the model was trained on (a store
prepared again from the same data by today's code words a few sentences differently: its words must overlap the
model's by 90 % or more).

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
    p.add_argument("--checkpoint", default=None, help="the model it is for (default: the bundled model)")
    p.add_argument("--out", type=Path, default=None, help="the bank file (default: the cache path of the model's "
                   "training vocabulary, where generation looks)")  # fmt: skip
    p.add_argument("--threads", type=int, default=None, help="torch CPU threads")
    p.add_argument("--overwrite", action="store_true", help="replace an existing bank file")


def run(args: argparse.Namespace) -> int:
    import torch

    from kinetext.atomic import refuse_existing
    from kinetext.data.store import DatasetStore, store_identity
    from kinetext.generation.generate import Generator
    from kinetext.generation.snap import bank_path, build_bank, save_bank
    from kinetext.models.masked import SidedSentenceEncoder

    if args.threads is not None:
        if not 1 <= args.threads <= 1024:
            raise ValueError(f"--threads must be in 1..1024, got {args.threads}")
        torch.set_num_threads(args.threads)
    store = DatasetStore.open(args.data)
    vocabulary = Generator.load(args.checkpoint).snapping.vocabulary
    if not vocabulary:
        raise ValueError(
            f"{args.checkpoint or 'the bundled model'}: records no training vocabulary to build a bank for"
        )
    out = args.out if args.out is not None else bank_path(vocabulary)
    if not args.overwrite:
        refuse_existing([out])
    started = time.monotonic()
    bank = build_bank(store, SidedSentenceEncoder(), vocabulary=vocabulary)
    save_bank(out, bank, store_identity(store))
    print(
        f"encoded {len(bank.texts)} training sentences of {store.path} in {time.monotonic() - started:.0f} s; "
        f"wrote {out}"
    )
    return 0
