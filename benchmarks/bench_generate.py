"""Generation speed and memory in a warm process: one sentence -> 125 frames (10 s at 12.5 Hz), and batches of 32.

Cases (each: median / p95 after warm-up):
- `b1_cached`: one sentence whose word features are already cached (the model and the positions only),
- `b1_new`: a different sentence every run (the text encoder runs too: what a user typing sentences sees),
- `b32_cached` / `b32_new`: 32 sentences in one `generate_batch` call -> motions/s.
`--reference` swaps in the straightforward decoder/LSTM (module by module, oneDNN LSTM) to measure the fast
paths' gain in the same process. Targets (issue 10): b1 <= 50 ms median, b32 >= 100 motions/s, peak RSS <= 1.5 GB.

    python benchmarks/bench_generate.py --checkpoint /tmp/ck.safetensors --threads 1
"""

from __future__ import annotations

import argparse
import itertools
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import load_now, machine, peak_rss_mib, set_threads, timeit, write_result  # noqa: E402

SUBJECTS = ("a person", "a man", "someone", "the woman", "a tired person", "an old man", "a child", "the dancer")
VERBS = ("walks forward", "runs", "jumps", "waves the right hand", "bows", "kicks", "turns left", "steps back")
ADVERBS = ("slowly", "quickly", "happily", "carefully", "angrily", "twice", "proudly", "gently")


def sentences():
    """An endless supply of distinct, valid sentences (8 x 8 x 8 = 512 before repeating)."""
    for s, v, a in itertools.cycle(itertools.product(SUBJECTS, VERBS, ADVERBS)):
        yield f"{s} {v} {a}"


def use_reference() -> None:
    """Run the straightforward paths (per-module decoder loop, oneDNN LSTM): the kernels' switch at `reference`."""
    os.environ["KINETEXT_KERNELS"] = "reference"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--checkpoint", default=None, help="default: the bundled checkpoint")
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--frames", type=int, default=125)
    p.add_argument("--batch", type=int, default=32)
    p.add_argument("--repeats", type=int, default=20)
    p.add_argument("--batch-repeats", type=int, default=5)
    p.add_argument("--reference", action="store_true", help="time the straightforward (unoptimised) paths")
    p.add_argument("--out", default=None)
    args = p.parse_args(argv)
    set_threads(args.threads)
    from kinetext.generation.generate import Generator

    t = time.perf_counter()
    gen = Generator.load(args.checkpoint)
    load_s = time.perf_counter() - t
    if args.reference:
        use_reference()
    supply = sentences()
    fixed = next(supply)
    n = args.frames
    res: dict = {"benchmark": "generate", "frames": n, "fps": gen.fps, "reference_paths": args.reference}
    res["load_s"] = load_s
    t = time.perf_counter()
    gen.generate(fixed, frames=n)
    res["first_call_s"] = time.perf_counter() - t  # includes loading the text model

    cases = {}
    cases["b1_cached"] = timeit(lambda: gen.generate(fixed, frames=n), args.repeats, warmup=3) | {"load_1m": load_now()}
    cases["b1_new"] = timeit(lambda: gen.generate(next(supply), frames=n), args.repeats, warmup=3) | {
        "load_1m": load_now()
    }
    batch = [next(supply) for _ in range(args.batch)]
    gen.generate_batch(batch, frames=n)
    cases["b32_cached"] = timeit(lambda: gen.generate_batch(batch, frames=n), args.batch_repeats, warmup=1) | {
        "load_1m": load_now()
    }
    cases["b32_new"] = timeit(
        lambda: gen.generate_batch([next(supply) for _ in range(args.batch)], frames=n), args.batch_repeats, warmup=1
    ) | {"load_1m": load_now()}
    for k in ("b32_cached", "b32_new"):
        cases[k]["motions_per_s"] = args.batch / cases[k]["median_s"]
    res["cases"] = cases
    res["peak_rss_mib"] = peak_rss_mib()
    res["targets"] = {
        "b1_median_s": 0.050,
        "b32_motions_per_s": 100,
        "peak_rss_mib": 1.5 * 1024,
    }
    res["machine"] = machine()
    name = "generate_reference" if args.reference else "generate"
    write_result(name, res, args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
