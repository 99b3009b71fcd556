"""Time one training step of the paper's model (discriminator + generator, as the trainer runs it).

Random inputs of the given shape (cached text features are just arrays, so this is what training costs once
features are cached). Reports median / p95 step time after warm-up, peak RSS, the step's floating-point
operations (counted on the reference path, so the same for both paths: torch's FlopCounterMode for the matrix
products it sees, plus an analytic count for the oneDNN LSTM kernel it cannot see), the achieved GFLOP/s, a
measured float32 matmul peak of this machine and the fraction of it reached, and machine information. With
`--reference`, the modules' own kernels + autograd + foreach Adam are timed too (KINETEXT_KERNELS=reference), and
with `--without-native` the kernels with their gate steps as PyTorch operations (KINETEXT_KERNELS=python), in the
same process; the optimised path is KINETEXT_KERNELS=native (built here if needed).

Timing runs in `--rounds` rounds (this VM's speed drifts by up to a third within minutes): each round measures the
matmul peak, then takes `--steps` steps of each path back to back, as the trainer takes them (the first step of
each block untimed: it finds the caches holding the other path's tensors). Each round's fraction uses that round's
peak; `--interleave` instead alternates the paths step by step (the layout of the runs before 2026-12-16 09:00).
JSON on stdout (and in --out).

    python benchmarks/bench_train.py --preset paper --threads 1 --reference
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import statistics
import sys
import time

import torch
from torch import nn


def rnn_flops(module: nn.RNNBase, inp: torch.Tensor) -> float:
    """Forward FLOPs of a GRU/LSTM over a (B, T, I) batch-first input: 2 * gates * (I + H) * H per step and layer."""
    gates = {"GRU": 3, "LSTM": 4, "RNN_TANH": 1, "RNN_RELU": 1}[module.mode]
    b, t, width = inp.shape[0], inp.shape[1], inp.shape[2]
    h = module.hidden_size
    total = 0.0
    for _ in range(module.num_layers):
        total += 2.0 * gates * (width + h) * h * b * t
        width = h
    return total


def _seen_by_counter(module: nn.RNNBase, shape: tuple[int, ...]) -> bool:
    """Does FlopCounterMode see this RNN's kernel (native GRU: yes, as matmuls; oneDNN LSTM: no)?"""
    from torch.utils.flop_counter import FlopCounterMode

    x = torch.randn(*shape, device=next(module.parameters()).device, requires_grad=True)
    counter = FlopCounterMode(display=False)
    with counter:
        module(x)
    return counter.get_total_flops() > 0.5 * rnn_flops(module, x)


def count_flops(step, model: nn.Module) -> dict:
    from torch.utils.flop_counter import FlopCounterMode

    calls: list[tuple[nn.RNNBase, tuple[int, ...]]] = []

    def hook(mod, args):
        calls.append((mod, tuple(args[0].shape)))

    handles = [m.register_forward_pre_hook(hook) for m in model.modules() if isinstance(m, nn.RNNBase)]
    counter = FlopCounterMode(display=False)
    with counter:
        step()
    for h in handles:
        h.remove()
    seen = float(counter.get_total_flops())
    unseen = 0.0
    for mod, shape in calls:
        if not _seen_by_counter(mod, (1, *shape[1:])):
            unseen += 3.0 * rnn_flops(mod, torch.empty(shape))  # forward + backward (input and weight gradients)
    return {"counted_by_torch": seen, "rnn_kernels_analytic": unseen, "total": seen + unseen}


def matmul_peak(sizes: tuple[int, ...] = (1024, 2048, 3072), repeats: int = 10) -> float:
    """The best float32 GFLOP/s of square products (the machine's measured peak at this thread count)."""
    best = 0.0
    for n in sizes:
        a = torch.randn(n, n)
        b = torch.randn(n, n)
        a @ b
        for _ in range(repeats):
            t = time.perf_counter()
            a @ b
            best = max(best, 2.0 * n**3 / (time.perf_counter() - t) / 1e9)
    return best


def copy_bandwidth(mib: int = 64, repeats: int = 5) -> float:
    """The best GB/s (bytes read + written) of copying a float32 buffer larger than the caches: the memory-bound
    share of a training step slows with it (the square products of `matmul_peak` do not)."""
    a = torch.randn(mib * 2**18)
    b = torch.empty_like(a)
    b.copy_(a)
    best = float("inf")
    for _ in range(repeats):
        t = time.perf_counter()
        b.copy_(a)
        best = min(best, time.perf_counter() - t)
    return 2 * a.numel() * 4 / best / 1e9


def machine() -> dict:
    cpu = platform.processor()
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    return {
        "cpu": cpu,
        "logical_cpus": os.cpu_count(),
        "torch_threads": torch.get_num_threads(),
        "load_average_1m": os.getloadavg()[0],
        "python": sys.version.split()[0],
        "torch": torch.__version__,
        "mkldnn": torch.backends.mkldnn.is_available(),
        "platform": platform.platform(),
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--preset", default="paper", choices=("paper", "cpu"))
    p.add_argument("--ablation", default=None)
    p.add_argument("--batch", type=int, default=32)
    p.add_argument("--frames", type=int, default=32)
    p.add_argument("--words", type=int, default=12, help="words per sentence")
    p.add_argument("--text-dim", type=int, default=None, help="K (default: the default text encoder's)")
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--warmup", type=int, default=3)
    p.add_argument("--steps", type=int, default=5, help="timed steps of each path per round")
    p.add_argument("--rounds", type=int, default=3)
    p.add_argument("--interleave", action="store_true", help="alternate the paths step by step within a round")
    p.add_argument("--device", default="cpu")
    p.add_argument("--reference", action="store_true", help="also time the reference path, in the same process")
    p.add_argument(
        "--without-native",
        action="store_true",
        help="also time the optimised path with the fused C++ gate steps off (their PyTorch operations)",
    )
    p.add_argument("--out", default=None, help="also write the JSON here")
    args = p.parse_args(argv)
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)

    from kinetext import kernels
    from kinetext.config import make_config
    from kinetext.data.batches import Batch
    from kinetext.models.registry import build_model
    from kinetext.training.trainer import make_optimizer, train_step

    k = args.text_dim
    if k is None:
        from kinetext.text.encoders import DEFAULT_ENCODER, make_encoder

        k = int(make_encoder(DEFAULT_ENCODER).dim)
    cfg = make_config(args.preset, args.ablation)
    cfg.model.text_dim = k
    dev = torch.device(args.device)
    model = build_model(cfg).to(dev)
    b, t, w = args.batch, args.frames, args.words
    batch = Batch(
        torch.randn(b, t, 64), torch.full((b,), t), torch.randn(b, w, k), torch.full((b,), w, dtype=torch.long)
    ).to(dev)

    from kinetext.kernels import native

    def make_step(optimised: bool, fused_gates: bool = True):
        """One trainer step: `optimised` = as the trainer runs it (hand-written recurrences, fused Adam);
        otherwise the reference path (modules' own kernels + autograd, foreach Adam). Both flush denormals,
        as the trainer does on CPU."""
        opt = make_optimizer(model, cfg.optim)
        if not optimised:
            for g in opt.param_groups:
                g["fused"] = False

        mode = "reference" if not optimised else "native" if fused_gates else "python"

        def step() -> None:
            with kernels.use(mode):
                train_step(model, opt, batch, cfg.optim.grad_clip)
            if dev.type == "cuda":
                torch.cuda.synchronize()

        return step

    torch.set_flush_denormal(dev.type == "cpu")
    paths = {"optimised": make_step(True)}
    if args.without_native:
        paths["without_native"] = make_step(True, fused_gates=False)
    if args.reference:
        paths["reference"] = make_step(False)
    for _ in range(args.warmup):
        for step in paths.values():
            step()

    def timed(step) -> float:
        t0 = time.perf_counter()
        step()
        return time.perf_counter() - t0

    times: dict[str, list[float]] = {name: [] for name in paths}
    rounds = []
    for _ in range(args.rounds):  # the paths alternate within each round, so that speed drift hits them alike
        peak_r = matmul_peak() if dev.type == "cpu" else None
        copy_r = copy_bandwidth() if dev.type == "cpu" else None
        got: dict[str, list[float]] = {name: [] for name in paths}
        if args.interleave:
            for _ in range(args.steps):
                for name, step in paths.items():
                    got[name].append(timed(step))
        else:
            for name, step in paths.items():
                step()  # untimed: the caches still hold the previous path's tensors
                got[name] = [timed(step) for _ in range(args.steps)]
        for name in paths:
            times[name] += got[name]
        rounds.append(({name: statistics.median(ts) for name, ts in got.items()}, peak_r, copy_r))
    peaks = [pr for _, pr, _ in rounds if pr is not None]
    peak = max(peaks) if peaks else None
    # FLOPs of the model's maths, counted on the reference path (same for both paths)
    flops = count_flops(paths.get("reference", make_step(False)), model)
    torch.set_flush_denormal(False)
    per_round = [  # each round's fraction against the peak measured at its start
        {
            **{name: round(m, 4) for name, m in medians.items()},
            "matmul_peak_gflops": None if pr is None else round(pr, 1),
            "copy_gbps": None if cr is None else round(cr, 1),
            "fraction_of_peak": None if pr is None else round(flops["total"] / medians["optimised"] / 1e9 / pr, 3),
        }
        for medians, pr, cr in rounds
    ]

    def summary(ts: list[float]) -> dict:
        median = statistics.median(ts)
        p95 = sorted(ts)[min(len(ts) - 1, int(round(0.95 * (len(ts) - 1))))]
        achieved = flops["total"] / median / 1e9
        return {
            "step_seconds_median": round(median, 4),
            "step_seconds_p95": round(p95, 4),
            "step_seconds_all": [round(x, 4) for x in ts],
            "samples_per_second": round(b / median, 1),
            "achieved_gflops": round(achieved, 1),
            "fraction_of_measured_peak": None if peak is None else round(achieved / peak, 3),
        }

    out = {
        "preset": args.preset,
        "ablation": args.ablation,
        "device": str(dev),
        "batch": b,
        "frames": t,
        "words": w,
        "text_dim": k,
        "parameters": sum(p.numel() for p in model.parameters()),
        "warmup_steps": args.warmup,
        "timed_steps": args.steps * args.rounds,
        "layout": "interleaved steps" if args.interleave else "back-to-back blocks",
        **summary(times["optimised"]),
        "gflop_per_step": round(flops["total"] / 1e9, 2),
        "gflop_breakdown": {k2: round(v / 1e9, 2) for k2, v in flops.items()},
        "matmul_peak_gflops_measured": None if peak is None else round(peak, 1),
        "native_gates": native.gates() is not None,
        "without_native": summary(times["without_native"]) if "without_native" in times else None,
        "reference": summary(times["reference"]) if "reference" in times else None,
        "rounds": per_round,
        "peak_rss_mib": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1),
        "machine": machine(),
    }
    text = json.dumps(out, indent=1)
    print(text)
    if args.out:
        with open(args.out, "w") as fh:
            fh.write(text + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
