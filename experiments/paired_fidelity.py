"""The difference in pass rate between two checkpoints' action-fidelity results on the same units, with a 95 %
interval from a bootstrap over clips (a clip's units resampled together: they share a generation; a fresh-set
sentence is its own "clip", `fresh:ACTION:K`) and McNemar's exact p-value on the units that disagree.

python experiments/paired_fidelity.py A B [--draws 2000]
A, B: DIR:NAME:PATH, a checkpoint NAME's PATH results in DIR/fidelity.json (`kinetext evaluate ... --fidelity`),
e.g. results/new:bundled:user results/new:ext:user. Prints B's rate minus A's, in points, per action and overall.
"""

from __future__ import annotations

import argparse
from collections import defaultdict

import numpy as np
from card_table import load_result  # experiments/


def judgements(spec: str) -> dict[tuple, bool]:
    """DIR:NAME:PATH -> {(clip, segment, stream, action): passed}."""
    result, _ = load_result(spec)
    return {(j["clip_id"], j["segment"], j["stream"], j["content"]): bool(j["passed"]) for j in result["judgements"]}


def paired_difference(
    a: dict, b: dict, draws: int, seed: int = 0, units: list | None = None
) -> tuple[float, float, float]:
    """B minus A in points over `units` (default: all shared), with a clip-bootstrap 95 % interval."""
    units = sorted(set(a) & set(b)) if units is None else units
    by_clip: dict[str, list[float]] = defaultdict(list)
    for u in units:
        by_clip[u[0]].append(float(b[u]) - float(a[u]))
    clips = list(by_clip)
    sums = np.array([sum(by_clip[c]) for c in clips])
    counts = np.array([len(by_clip[c]) for c in clips])
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, len(clips), size=(draws, len(clips)))
    boot = sums[idx].sum(1) / counts[idx].sum(1)
    lo, hi = np.percentile(boot, [2.5, 97.5])
    return 100 * sums.sum() / counts.sum(), 100 * lo, 100 * hi


def mcnemar(a: dict, b: dict, units: list) -> float:
    """McNemar's exact two-sided p-value: of the units where exactly one of A and B passes, is B's share 1/2?"""
    from scipy.stats import binomtest

    b_only = sum(1 for u in units if b[u] and not a[u])
    a_only = sum(1 for u in units if a[u] and not b[u])
    return 1.0 if a_only + b_only == 0 else float(binomtest(b_only, a_only + b_only, 0.5).pvalue)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("a")
    ap.add_argument("b")
    ap.add_argument("--draws", type=int, default=2000)
    args = ap.parse_args()
    a, b = judgements(args.a), judgements(args.b)
    shared = sorted(set(a) & set(b))
    if len(shared) != len(a) or len(shared) != len(b):
        raise SystemExit(f"the two results judge different units ({len(a)} and {len(b)}, {len(shared)} shared)")
    print("| action | units | A | B | B - A (points) | 95 % interval | McNemar p |")
    print("| --- | ---: | ---: | ---: | ---: | --- | ---: |")
    actions = sorted({u[3] for u in shared})
    for act in [*actions, None]:
        units = [u for u in shared if act is None or u[3] == act]
        d, lo, hi = paired_difference(a, b, args.draws, units=units)
        ra, rb = (100 * np.mean([x[u] for u in units]) for x in (a, b))
        name = "**all**" if act is None else act
        p = mcnemar(a, b, units)
        print(f"| {name} | {len(units)} | {ra:.0f}% | {rb:.0f}% | {d:+.1f} | [{lo:+.1f}, {hi:+.1f}] | {p:.2g} |")


if __name__ == "__main__":
    main()
