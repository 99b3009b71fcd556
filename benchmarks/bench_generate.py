"""Generation speed and memory in a warm process: one sentence -> 125 frames (10 s at 12.5 Hz), and batches of 32.

Cases (each: median / p95 after warm-up):
- `b1_cached`: one sentence whose word features are already cached (the model and the positions only),
- `b1_new`: a different sentence every run (the text encoder runs too: what a user typing sentences sees),
- `b32_cached` / `b32_new`: 32 sentences in one `generate_batch` call -> motions/s.
`--reference` swaps in the straightforward decoder/LSTM (module by module, oneDNN LSTM) to measure the fast
paths' gain in the same process. `--profile`: where the time of the b32 case goes (cProfile: seconds per batch of
the kinetext functions and the torch kernels). `--decoding JSON`: decoding settings of a token generator (e.g.
'{"iterations": 5}'), to time options against the defaults. The family comes from the file (`Generator.load`);
targets per family: the paper model (issue 10) b1 <= 50 ms median, b32 >= 100 motions/s, peak RSS <= 1.5 GB; the
token generator (issue 31) b1 <= 100 ms, b32 >= 100 motions/s on 2 threads, peak RSS <= 1 GB. Results:
benchmarks/results/generate.json (paper model), generate_masked.json (token generator).

    python benchmarks/bench_generate.py --checkpoint /tmp/ck.safetensors --threads 1
"""

from __future__ import annotations

import argparse
import cProfile
import itertools
import json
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


TARGETS = {  # per family (the class `Generator.load` returns): the issue that set them
    "Generator": {"issue": 10, "b1_median_s": 0.050, "b32_motions_per_s": 100, "peak_rss_mib": 1.5 * 1024},
    "MaskedGenerator": {"issue": 31, "b1_median_s": 0.100, "b32_motions_per_s": 100, "peak_rss_mib": 1024},
}
FAMILY_NAMES = {"Generator": "generate", "MaskedGenerator": "generate_masked"}


def profile(fn, repeats: int, top: int = 25) -> dict:
    """`fn` run `repeats` times under cProfile: seconds per run of the kinetext functions (cumulative: with what
    they call) and of the torch / numpy built-ins (their own time), the largest first."""
    import pstats

    prof = cProfile.Profile()
    prof.enable()
    for _ in range(repeats):
        fn()
    prof.disable()
    stats = pstats.Stats(prof).stats  # {(file, line, name): (calls, primitive, tottime, cumtime, callers)}
    ours, builtins = {}, {}
    for (file, line, name), (calls, _, tottime, cumtime, _) in stats.items():
        if "/kinetext/" in file:
            key = f"{file.split('/kinetext/', 1)[1]}:{line}({name})"
            ours[key] = {"s_per_run": cumtime / repeats, "calls_per_run": calls / repeats}
        elif file == "~":
            builtins[name] = {"s_per_run": tottime / repeats, "calls_per_run": calls / repeats}
    total = sum(v["s_per_run"] for v in builtins.values())

    def largest(d):
        return dict(sorted(d.items(), key=lambda kv: -kv[1]["s_per_run"])[:top])

    return {"repeats": repeats, "kinetext_cumulative": largest(ours), "builtins_own": largest(builtins),
            "builtins_total_s_per_run": total}  # fmt: skip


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
    p.add_argument("--profile", action="store_true", help="also profile the b32 case (cProfile)")
    p.add_argument("--decoding", default=None, help="a token generator's decoding settings, JSON (e.g. iterations)")
    p.add_argument("--out", default=None)
    args = p.parse_args(argv)
    set_threads(args.threads)
    from kinetext.generation.generate import Generator

    t = time.perf_counter()
    gen = Generator.load(args.checkpoint)
    load_s = time.perf_counter() - t
    family = type(gen).__name__
    if args.reference:
        use_reference()
    if args.decoding is not None:
        if not hasattr(gen, "decoding"):
            raise SystemExit(f"--decoding: a {family} has no decoding settings (a token generator has)")
        gen.decoding = {**gen.decoding, **json.loads(args.decoding)}
    supply = sentences()
    fixed = next(supply)
    n = args.frames
    res: dict = {"benchmark": "generate", "family": family, "frames": n, "fps": gen.fps,
                 "reference_paths": args.reference}  # fmt: skip
    if hasattr(gen, "decoding"):
        res["decoding"] = gen.decoding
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
    if args.profile:
        res["profile_b32_cached"] = profile(lambda: gen.generate_batch(batch, frames=n), args.batch_repeats)
    res["peak_rss_mib"] = peak_rss_mib()
    res["targets"] = TARGETS.get(family, TARGETS["Generator"])
    res["machine"] = machine()
    name = FAMILY_NAMES.get(family, "generate") + ("_reference" if args.reference else "")
    write_result(name, res, args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
