"""Copy a checkpoint trained before the trainer wrote the header field "vocabulary" (the training words that
`kinetext.text.lexicon` reads as known), with the field added from its store's training split; weights untouched.

python experiments/add_vocabulary.py CHECKPOINT --data STORE --out NEW.safetensors
STORE: the store the checkpoint was trained on.
"""

from __future__ import annotations

import argparse
import shutil
from pathlib import Path

from kinetext.data.store import DatasetStore, training_vocabulary
from kinetext.models.bundle import read_header, update_header


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("checkpoint")
    ap.add_argument("--data", required=True)
    ap.add_argument("--out", required=True)
    a = ap.parse_args()
    if Path(a.out).exists():
        raise SystemExit(f"{a.out}: exists; choose another --out")
    read_header(a.checkpoint)  # a kinetext checkpoint, or a one-line CheckpointError
    vocabulary = training_vocabulary(DatasetStore.open(a.data))
    shutil.copyfile(a.checkpoint, a.out)
    update_header(a.out, {"vocabulary": vocabulary})
    print(f"{a.out}: {len(vocabulary)} training words")


if __name__ == "__main__":
    main()
