"""A token generator's decoding settings against each other: 32 sentences -> 125 frames each, per setting, in one
warm process, the settings taken in turn round after round (so a change of the machine's load falls on all alike).

Each setting is a dict merged over the generator's own decoding (`MaskedGenerator.decoding`: iterations, guidance,
layers, ...); the first is the defaults ({}). Reports wall and CPU medians per batch and motions/s, and the share of
requests whose codes equal the defaults' (1.0 only for a setting that changes nothing). For the lead's choice of an
option that changes the takes (fewer iterations, no guidance): their fidelity is measured elsewhere.

    python benchmarks/bench_decoding.py --checkpoint /tmp/masked.safetensors --threads 1 \\
        --settings '[{}, {"guidance": 0}, {"iterations": 5}]'
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import load_now, machine, peak_rss_mib, set_threads, write_result  # noqa: E402
from bench_generate import sentences  # noqa: E402

DEFAULT_SETTINGS = '[{}, {"guidance": 0}, {"iterations": 5}, {"iterations": 5, "guidance": 0}, {"layers": 3}]'


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--checkpoint", required=True, help="a token generator file (its tokenizer beside it)")
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--frames", type=int, default=125)
    p.add_argument("--batch", type=int, default=32)
    p.add_argument("--rounds", type=int, default=5)
    p.add_argument("--settings", default=DEFAULT_SETTINGS, help="JSON list of decoding dicts; the first: {}")
    p.add_argument("--out", default=None)
    args = p.parse_args(argv)
    set_threads(args.threads)
    from kinetext.generation.generate import Generator

    gen = Generator.load(args.checkpoint)
    if not hasattr(gen, "decoding"):
        raise SystemExit(f"{args.checkpoint}: not a token generator (a {type(gen).__name__} has no decoding)")
    settings = json.loads(args.settings)
    if not isinstance(settings, list) or not all(isinstance(s, dict) for s in settings) or not settings:
        raise SystemExit("--settings must be a JSON list of dicts")
    defaults = dict(gen.decoding)
    supply = sentences()
    batch = [next(supply) for _ in range(args.batch)]
    walls: list[list[float]] = [[] for _ in settings]
    cpus: list[list[float]] = [[] for _ in settings]
    loads = []
    reference = None
    same = []
    for round_ in range(args.rounds + 1):  # round 0 warms up and records the codes
        for i, s in enumerate(settings):
            gen.decoding = {**defaults, **s}
            c, t = time.process_time(), time.perf_counter()
            out = gen.generate_batch(batch, frames=args.frames)
            wall, cpu = time.perf_counter() - t, time.process_time() - c
            if round_ == 0:
                feats = [g.features for g in out]
                reference = feats if i == 0 else reference
                same.append(sum(bool((a == b).all()) for a, b in zip(feats, reference, strict=True)) / len(feats))
                continue
            walls[i].append(wall)
            cpus[i].append(cpu)
        loads.append(load_now())
    gen.decoding = defaults
    rows = []
    for i, s in enumerate(settings):
        w, c = statistics.median(walls[i]), statistics.median(cpus[i])
        rows.append({"setting": s, "decoding": {**defaults, **s}, "wall_median_s": w, "cpu_median_s": c,
                     "motions_per_s": args.batch / w, "motions_per_cpu_s": args.batch / c,
                     "wall_vs_defaults": w / statistics.median(walls[0]), "takes_as_defaults": same[i],
                     "walls_s": walls[i]})  # fmt: skip
    res = {"benchmark": "decoding", "family": type(gen).__name__, "batch": args.batch, "frames": args.frames,
           "rounds": args.rounds, "settings": rows, "load_1m_each_round": loads, "peak_rss_mib": peak_rss_mib(),
           "machine": machine()}  # fmt: skip
    write_result("decoding_masked", res, args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
